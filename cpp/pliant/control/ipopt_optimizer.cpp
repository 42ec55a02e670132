#include "ipopt_optimizer.hpp"

#include <pliant/common/timer.hpp>
#include <pliant/control/collision_barrier.hpp>
#include <pliant/control/joint_limit_barrier.hpp>

#include <IpIpoptApplication.hpp>
#include <IpTNLP.hpp>

#include <cmath>
#include <limits>

namespace pliant {
namespace {

constexpr double kNearPairs = 0.05;   // m: sphere pairs closer than this become constraints
constexpr double kTrustRadius = 0.3;  // rad
constexpr int kMaxRounds = 20;
using Ipopt::Number;
using IpIndex = Ipopt::Index;

// The lowest-cost iterate seen that keeps every sphere pair apart. Ipopt's iterates satisfy the
// bounds but not the constraints until it converges, so a run stopped early (iterations, time)
// returns this one, never a pose with the robot in collision.
struct FeasibleBest {
  VecX theta, x;
  double cost = std::numeric_limits<double>::infinity();
};

class ThetaTnlp final : public Ipopt::TNLP {
 public:
  ThetaTnlp(ReducedProblem& problem, const Objective& cost, const CollisionBarrier* collisions,
            std::vector<int> pairs, const VecX& start, const VecX& lower, const VecX& upper,
            const OptimizerOptions& options, OptimizationResult& result, const Timer& clock, FeasibleBest& best)
      : problem_(problem), cost_(cost), collisions_(collisions), pairs_(std::move(pairs)), start_(start),
        lower_(lower), upper_(upper), iteration_offset_(result.iterations),
        options_(options), result_(result), clock_(clock), best_(best), base_theta_(problem.scene().theta()),
        base_x_(problem.scene().positions()) {}

  bool get_nlp_info(IpIndex& n, IpIndex& m, IpIndex& nnz_jac_g, IpIndex& nnz_h_lag, IndexStyleEnum& style) override {
    n = static_cast<IpIndex>(start_.size());
    m = static_cast<IpIndex>(pairs_.size());
    nnz_jac_g = m * n;
    nnz_h_lag = n * (n + 1) / 2;  // dense lower triangle of the Gauss-Newton Hessian
    style = C_STYLE;
    return true;
  }

  bool get_bounds_info(IpIndex n, Number* x_l, Number* x_u, IpIndex m, Number* g_l, Number* g_u) override {
    for (IpIndex k = 0; k < n; ++k) {
      x_l[k] = lower_[k];
      x_u[k] = upper_[k];
    }
    for (IpIndex p = 0; p < m; ++p) {
      g_l[p] = 0.0;
      g_u[p] = 2e19;  // Ipopt's +infinity
    }
    return true;
  }

  bool get_starting_point(IpIndex n, bool, Number* x, bool, Number*, Number*, IpIndex, bool, Number*) override {
    for (IpIndex k = 0; k < n; ++k) x[k] = start_[k];
    return true;
  }

  bool eval_f(IpIndex n, const Number* x, bool new_x, Number& f) override {
    if (!update(n, x, new_x)) return false;
    f = cost_.value(problem_.scene().positions(), problem_.scene().theta());
    return std::isfinite(f);
  }

  bool eval_grad_f(IpIndex n, const Number* x, bool new_x, Number* grad) override {
    if (!update(n, x, new_x)) return false;
    VecX gx, gt;
    cost_.gradient(problem_.scene().positions(), problem_.scene().theta(), gx, gt);
    if (cost_.depends_on_x()) gt += problem_.scene().adjoint(gx);
    for (IpIndex k = 0; k < n; ++k) grad[k] = gt[k];
    return gt.allFinite();
  }

  bool eval_g(IpIndex n, const Number* x, bool, IpIndex m, Number* g) override {
    if (m == 0) return true;
    const VecX d = collisions_->distances(Eigen::Map<const VecX>(x, n));
    for (IpIndex p = 0; p < m; ++p) g[p] = d[pairs_[static_cast<size_t>(p)]];
    return true;
  }

  bool eval_jac_g(IpIndex n, const Number* x, bool, IpIndex m, IpIndex, IpIndex* rows, IpIndex* cols, Number* values) override {
    if (m == 0) return true;
    if (values == nullptr) {
      for (IpIndex p = 0, e = 0; p < m; ++p)
        for (IpIndex k = 0; k < n; ++k, ++e) {
          rows[e] = p;
          cols[e] = k;
        }
      return true;
    }
    const RobotModel& robot = problem_.scene().robot();
    RobotData data(robot);
    forward_kinematics(robot, data, Eigen::Map<const VecX>(x, n));
    const CollisionModel& c = collisions_->collision();
    VecX row(n);
    for (IpIndex p = 0, e = 0; p < m; ++p) {
      c.pair_gradient(robot, data, pairs_[static_cast<size_t>(p)], row);
      for (IpIndex k = 0; k < n; ++k, ++e) values[e] = row[k];
    }
    return true;
  }

  // Gauss-Newton approximation of the Lagrangian Hessian: sigma (J^T J + H_theta) from the
  // least-squares terms' sensitivity Jacobian and the theta-only terms; constraint curvature is
  // left out (positive semi-definite, the same model the in-house Levenberg-Marquardt uses).
  bool eval_h(IpIndex n, const Number* x, bool new_x, Number sigma, IpIndex, const Number*, bool, IpIndex,
              IpIndex* rows, IpIndex* cols, Number* values) override {
    if (values == nullptr) {
      for (IpIndex i = 0, e = 0; i < n; ++i)
        for (IpIndex j = 0; j <= i; ++j, ++e) {
          rows[e] = i;
          cols[e] = j;
        }
      return true;
    }
    if (!update(n, x, new_x)) return false;
    const MatX J = problem_.residual_jacobian();
    const MatX H = sigma * (J.transpose() * J + problem_.theta_hessian());
    for (IpIndex i = 0, e = 0; i < n; ++i)
      for (IpIndex j = 0; j <= i; ++j, ++e) values[e] = H(i, j);
    return H.allFinite();
  }

  bool intermediate_callback(Ipopt::AlgorithmMode, IpIndex iter, Number obj, Number, Number, Number, Number, Number,
                             Number, Number, IpIndex, const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
    result_.iterations = iteration_offset_ + iter;
    result_.history.push_back({clock_.seconds(), problem_.mean_error(), obj});
    // trial points start from the last iterate's equilibrium, keeping every solve on its branch
    base_theta_ = problem_.scene().theta();
    base_x_ = problem_.scene().positions();
    if (obj < best_.cost && (collisions_ == nullptr || collisions_->distances(base_theta_).minCoeff() >= 0.0)) {
      best_.cost = obj;
      best_.theta = base_theta_;
      best_.x = base_x_;
    }
    if (options_.error_tolerance > 0 && problem_.mean_error() <= options_.error_tolerance) {
      reached_error_ = true;
      return false;
    }
    return clock_.seconds() <= options_.time_limit;
  }

  void finalize_solution(Ipopt::SolverReturn status, IpIndex n, const Number* x, const Number*, const Number*, IpIndex,
                         const Number*, const Number*, Number, const Ipopt::IpoptData*,
                         Ipopt::IpoptCalculatedQuantities*) override {
    status_ = status;
    final_theta_ = problem_.clamp(Eigen::Map<const VecX>(x, n));
  }

  Ipopt::SolverReturn status() const { return status_; }
  const VecX& final_theta() const { return final_theta_; }
  bool reached_error() const { return reached_error_; }

 private:
  bool update(IpIndex n, const Number* x, bool new_x) {
    const VecX theta = problem_.clamp(Eigen::Map<const VecX>(x, n));
    if (!new_x && problem_.scene().solved() && theta == problem_.scene().theta()) return true;
    problem_.scene().set_state(base_theta_, base_x_);
    return problem_.evaluate(theta, nullptr, nullptr, true);
  }

  ReducedProblem& problem_;
  const Objective& cost_;
  const CollisionBarrier* collisions_;
  std::vector<int> pairs_;
  VecX start_, lower_, upper_;
  int iteration_offset_ = 0;
  const OptimizerOptions& options_;
  OptimizationResult& result_;
  const Timer& clock_;
  FeasibleBest& best_;
  VecX base_theta_, base_x_;
  Ipopt::SolverReturn status_ = Ipopt::INTERNAL_ERROR;
  VecX final_theta_;
  bool reached_error_ = false;
};

}  // namespace

OptimizationResult minimize_with_ipopt(ReducedProblem& problem, ConstRef<VecX> theta_start, const OptimizerOptions& options) {
  Timer clock;
  const long solves0 = problem.scene().statics_solves(), factorizations0 = problem.scene().factorizations();
  OptimizationResult r;
  // the cost: every term but the barriers, which become bounds and constraints
  Objective cost;
  const CollisionBarrier* collisions = nullptr;
  for (const auto& t : problem.objective().terms()) {
    if (dynamic_cast<const JointLimitBarrier*>(t.get()) != nullptr) continue;
    if (const auto* c = dynamic_cast<const CollisionBarrier*>(t.get())) {
      collisions = c;
      continue;
    }
    cost.add_term(t);
  }
  ReducedProblem cost_problem(problem.scene(), cost);
  const VecX start = problem.clamp(theta_start);
  if (!problem.evaluate(start, nullptr, nullptr)) {
    r.status = OptimizerStatus::STATICS_FAILED;
    r.message = "statics failed at the start configuration";
  } else {
    r.history.push_back({clock.seconds(), problem.mean_error(), cost.value(problem.scene().positions(), start)});
    // Constrain only the sphere pairs that are near (within kNearPairs) at the start; if the
    // solution brings another pair into contact, add the near pairs there and solve again.
    std::vector<int> pairs;
    std::vector<char> in_set(collisions ? static_cast<size_t>(collisions->collision().num_pairs()) : 0, 0);
    auto add_near = [&](const VecX& theta) {
      if (!collisions) return;
      const VecX d = collisions->distances(theta);
      for (Index p = 0; p < d.size(); ++p)
        if (d[p] < kNearPairs && !in_set[static_cast<size_t>(p)]) {
          in_set[static_cast<size_t>(p)] = 1;
          pairs.push_back(static_cast<int>(p));
        }
    };
    add_near(start);
    VecX from = start;
    // The Gauss-Newton Hessian makes Ipopt take full Newton steps; a trust region of
    // kTrustRadius around the current centre (intersected with the joint limits) keeps each
    // solve near the equilibrium branch it started on. When a solution ends on the region's
    // edge, the region moves there and Ipopt runs again.
    FeasibleBest best;
    for (int round = 0; round < kMaxRounds; ++round) {
      // one iteration budget for all rounds together
      if (r.iterations >= options.max_iterations) {
        r.status = OptimizerStatus::MAX_ITERATIONS;
        break;
      }
      const VecX lower = (from.array() - kTrustRadius).max(problem.lower().array()).matrix();
      const VecX upper = (from.array() + kTrustRadius).min(problem.upper().array()).matrix();
      Ipopt::SmartPtr<ThetaTnlp> nlp =
          new ThetaTnlp(cost_problem, cost, collisions, pairs, from, lower, upper, options, r, clock, best);
      Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
      app->Options()->SetIntegerValue("print_level", 0);
      app->Options()->SetStringValue("sb", "yes");  // no banner
      app->Options()->SetIntegerValue("max_iter", options.max_iterations - r.iterations);
      app->Options()->SetNumericValue("tol", std::max(options.gradient_tolerance, 1e-12));
      if (std::isfinite(options.time_limit))
        app->Options()->SetNumericValue("max_cpu_time", std::max(1e-3, options.time_limit - clock.seconds()));
      // start as a warm start: we begin at a good interior point, so a large initial barrier
      // parameter would only pull the joints toward the middle of their ranges
      app->Options()->SetNumericValue("mu_init", 1e-6);
      app->Options()->SetStringValue("mu_strategy", "monotone");
      app->Options()->SetNumericValue("bound_push", 1e-8);
      app->Options()->SetNumericValue("bound_frac", 1e-8);
      app->Options()->SetStringValue("nlp_scaling_method", "none");
      if (app->Initialize() != Ipopt::Solve_Succeeded) {
        r.status = OptimizerStatus::FAILED;
        r.message = "Ipopt failed to initialise";
        break;
      }
      const Ipopt::ApplicationReturnStatus st = app->OptimizeTNLP(Ipopt::GetRawPtr(nlp));
      if (nlp->final_theta().size() > 0 && !(nlp->final_theta() == problem.scene().theta()))
        problem.evaluate(nlp->final_theta(), nullptr, nullptr);
      if (st == Ipopt::Solve_Succeeded || st == Ipopt::Solved_To_Acceptable_Level || nlp->reached_error()) {
        r.status = OptimizerStatus::CONVERGED;
      } else if (st == Ipopt::Maximum_Iterations_Exceeded) {
        r.status = OptimizerStatus::MAX_ITERATIONS;
      } else if (st == Ipopt::Maximum_CpuTime_Exceeded || st == Ipopt::User_Requested_Stop) {
        r.status = OptimizerStatus::TIME_LIMIT;
      } else {
        r.status = OptimizerStatus::FAILED;
        r.message = "Ipopt returned status " + std::to_string(static_cast<int>(st));
      }
      const VecX& at = problem.scene().theta();
      bool on_edge = false;
      for (Index k = 0; k < at.size(); ++k)
        on_edge = on_edge || (lower[k] > problem.lower()[k] && at[k] <= lower[k] + 1e-6) ||
                  (upper[k] < problem.upper()[k] && at[k] >= upper[k] - 1e-6);
      bool violated = false;
      if (collisions) {
        const VecX d = collisions->distances(at);
        for (Index p = 0; p < d.size(); ++p) violated = violated || (d[p] < 0 && !in_set[static_cast<size_t>(p)]);
      }
      if ((!on_edge && !violated) || r.status == OptimizerStatus::FAILED || clock.seconds() > options.time_limit) break;
      add_near(at);
      from = at;
    }
    if (collisions && collisions->distances(problem.scene().theta()).minCoeff() < 0.0) {
      if (best.theta.size() > 0) {
        problem.scene().set_state(best.theta, best.x);
        r.message += std::string(r.message.empty() ? "" : "; ") +
                     "the last iterate had links in collision: returned the best collision-free iterate";
      } else {
        r.status = OptimizerStatus::FAILED;
        r.message += std::string(r.message.empty() ? "" : "; ") + "no collision-free iterate found";
      }
      if (r.status == OptimizerStatus::CONVERGED) r.status = OptimizerStatus::MAX_ITERATIONS;
    }
  }
  fill_result(problem, solves0, factorizations0, clock.seconds(), r);
  return r;
}

}  // namespace pliant
