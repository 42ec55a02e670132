#include "ipopt_optimizer.hpp"

#include <pliant/common/timer.hpp>
#include <pliant/control/collision_barrier.hpp>
#include <pliant/control/joint_limit_barrier.hpp>

#include <IpIpoptApplication.hpp>
#include <IpTNLP.hpp>

#include <cmath>

namespace pliant {
namespace {

using Ipopt::Number;
using IpIndex = Ipopt::Index;

class ThetaTnlp final : public Ipopt::TNLP {
 public:
  ThetaTnlp(ReducedProblem& problem, const Objective& cost, const CollisionBarrier* collisions, const VecX& start,
            const OptimizerOptions& options, OptimizationResult& result, const Timer& clock)
      : problem_(problem), cost_(cost), collisions_(collisions), start_(start), options_(options), result_(result),
        clock_(clock) {}

  bool get_nlp_info(IpIndex& n, IpIndex& m, IpIndex& nnz_jac_g, IpIndex& nnz_h_lag, IndexStyleEnum& style) override {
    n = static_cast<IpIndex>(start_.size());
    m = collisions_ ? collisions_->collision().num_pairs() : 0;
    nnz_jac_g = m * n;
    nnz_h_lag = 0;  // limited-memory quasi-Newton
    style = C_STYLE;
    return true;
  }

  bool get_bounds_info(IpIndex n, Number* x_l, Number* x_u, IpIndex m, Number* g_l, Number* g_u) override {
    for (IpIndex k = 0; k < n; ++k) {
      x_l[k] = problem_.lower()[k];
      x_u[k] = problem_.upper()[k];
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
    for (IpIndex p = 0; p < m; ++p) g[p] = d[p];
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
    MatX J(m, n);
    collisions_->collision().distance_jacobian(robot, data, J);
    for (IpIndex p = 0, e = 0; p < m; ++p)
      for (IpIndex k = 0; k < n; ++k, ++e) values[e] = J(p, k);
    return true;
  }

  bool intermediate_callback(Ipopt::AlgorithmMode, IpIndex iter, Number obj, Number, Number, Number, Number, Number,
                             Number, Number, IpIndex, const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
    result_.iterations = iter;
    result_.history.push_back({clock_.seconds(), problem_.mean_error(), obj});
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
    return problem_.evaluate(theta, nullptr, nullptr);
  }

  ReducedProblem& problem_;
  const Objective& cost_;
  const CollisionBarrier* collisions_;
  VecX start_;
  const OptimizerOptions& options_;
  OptimizationResult& result_;
  const Timer& clock_;
  Ipopt::SolverReturn status_ = Ipopt::INTERNAL_ERROR;
  VecX final_theta_;
  bool reached_error_ = false;
};

}  // namespace

OptimizationResult minimize_with_ipopt(ReducedProblem& problem, ConstRef<VecX> theta_start, const OptimizerOptions& options) {
  Timer clock;
  const long solves0 = problem.scene().statics_solves();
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
    Ipopt::SmartPtr<ThetaTnlp> nlp = new ThetaTnlp(cost_problem, cost, collisions, start, options, r, clock);
    Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
    app->Options()->SetIntegerValue("print_level", 0);
    app->Options()->SetStringValue("sb", "yes");  // no banner
    app->Options()->SetStringValue("hessian_approximation", "limited-memory");
    app->Options()->SetIntegerValue("max_iter", options.max_iterations);
    app->Options()->SetNumericValue("tol", std::max(options.gradient_tolerance, 1e-12));
    if (std::isfinite(options.time_limit)) app->Options()->SetNumericValue("max_cpu_time", options.time_limit);
    app->Options()->SetStringValue("mu_strategy", "adaptive");
    if (app->Initialize() != Ipopt::Solve_Succeeded) {
      r.status = OptimizerStatus::FAILED;
      r.message = "Ipopt failed to initialise";
    } else {
      const Ipopt::ApplicationReturnStatus st = app->OptimizeTNLP(Ipopt::GetRawPtr(nlp));
      if (nlp->final_theta().size() > 0) problem.evaluate(nlp->final_theta(), nullptr, nullptr);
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
    }
  }
  r.theta = problem.scene().theta();
  r.x = problem.scene().positions();
  r.objective = problem.value();
  r.mean_error = problem.mean_error();
  r.statics_solves = problem.scene().statics_solves() - solves0;
  r.wall_time = clock.seconds();
  return r;
}

}  // namespace pliant
