#include "optimizer.hpp"

#include <pliant/common/errors.hpp>
#include <pliant/common/timer.hpp>
#include <pliant/control/ipopt_optimizer.hpp>

#include <Eigen/Cholesky>
#include <cmath>
#include <deque>
#include <sstream>

namespace pliant {

const char* to_string(OptimizerMethod m) {
  switch (m) {
    case OptimizerMethod::BFGS: return "bfgs";
    case OptimizerMethod::LBFGS: return "lbfgs";
    case OptimizerMethod::GAUSS_NEWTON: return "gauss_newton";
    case OptimizerMethod::IPOPT: return "ipopt";
  }
  return "unknown";
}

OptimizerMethod optimizer_method_from_string(const std::string& name) {
  if (name == "bfgs") return OptimizerMethod::BFGS;
  if (name == "lbfgs" || name == "l-bfgs") return OptimizerMethod::LBFGS;
  if (name == "gauss_newton" || name == "lm" || name == "levenberg_marquardt") return OptimizerMethod::GAUSS_NEWTON;
  if (name == "ipopt") return OptimizerMethod::IPOPT;
  throw_invalid("unknown optimizer '", name, "' (bfgs, lbfgs, gauss_newton, ipopt)");
}

const char* to_string(OptimizerStatus s) {
  switch (s) {
    case OptimizerStatus::CONVERGED: return "CONVERGED";
    case OptimizerStatus::MAX_ITERATIONS: return "MAX_ITERATIONS";
    case OptimizerStatus::TIME_LIMIT: return "TIME_LIMIT";
    case OptimizerStatus::LINE_SEARCH_FAILED: return "LINE_SEARCH_FAILED";
    case OptimizerStatus::PHYSICS_CHECK_FAILED: return "PHYSICS_CHECK_FAILED";
    case OptimizerStatus::STATICS_FAILED: return "STATICS_FAILED";
    case OptimizerStatus::FAILED: return "FAILED";
  }
  return "UNKNOWN";
}

bool OptimizerOptions::is_valid(std::string* why) const {
  auto fail = [&](const char* m) {
    if (why != nullptr) *why = m;
    return false;
  };
  if (max_iterations < 1) return fail("max_iterations must be >= 1");
  if (!(gradient_tolerance >= 0) || !(relative_tolerance >= 0) || !(error_tolerance >= 0))
    return fail("tolerances must be non-negative");
  if (!(time_limit > 0)) return fail("time_limit must be positive");
  if (!(max_step > 0) || !std::isfinite(max_step)) return fail("max_step must be positive and finite");
  if (lbfgs_memory < 1) return fail("lbfgs_memory must be >= 1");
  if (max_line_search_steps < 1) return fail("max_line_search_steps must be >= 1");
  if (!(armijo > 0 && armijo < 0.5)) return fail("armijo must lie in (0, 0.5)");
  if (!(initial_damping > 0)) return fail("initial_damping must be positive");
  if (!(max_acceleration_ratio > 0) || !std::isfinite(max_acceleration_ratio))
    return fail("max_acceleration_ratio must be positive and finite");
  return true;
}

std::string OptimizationResult::brief_report() const {
  std::ostringstream s;
  s << to_string(status) << ": " << iterations << " iterations, " << statics_solves << " statics solves, mean error "
    << mean_error_mm() << " mm, objective " << objective << ", " << wall_time * 1e3 << " ms";
  if (!message.empty()) s << "; " << message;
  return s.str();
}

bool ThetaOptimizer::start(ReducedProblem& problem, ConstRef<VecX> theta) {
  const VecX t = problem.clamp(theta);
  double f;
  VecX g;
  if (!problem.evaluate(t, &f, &g)) return false;
  accept(problem, f, g);
  reset_memory();
  return true;
}

bool ThetaOptimizer::refresh(ReducedProblem& problem) {
  return_to_current(problem);
  return problem.evaluate(theta_, &f_, &g_);
}

bool ThetaOptimizer::converged(double f_before) const {
  if (g_.size() > 0 && g_.cwiseAbs().maxCoeff() <= options_.gradient_tolerance) return true;
  return std::abs(f_before - f_) <= options_.relative_tolerance * std::max(std::abs(f_before), 1e-300);
}

OptimizerStatus ThetaOptimizer::line_search(ReducedProblem& problem, const VecX& p_in) {
  VecX p = p_in;
  const double longest = p.cwiseAbs().maxCoeff();
  if (!(longest > 0) || !std::isfinite(longest)) return OptimizerStatus::LINE_SEARCH_FAILED;
  if (longest > options_.max_step) p *= options_.max_step / longest;
  double alpha = 1.0;
  VecX g;
  double f = 0.0;
  for (int ls = 0; ls < options_.max_line_search_steps; ++ls, alpha *= 0.5) {
    const VecX trial = problem.clamp(theta_ + alpha * p);
    const VecX step = trial - theta_;
    const double slope = g_.dot(step);
    if (step.cwiseAbs().maxCoeff() == 0.0) break;
    if (slope >= 0) continue;  // projection turned the step uphill: shorten it
    // every trial starts from the current equilibrium, so all stay on its branch
    return_to_current(problem);
    if (!problem.evaluate_trial(trial, &f)) continue;  // statics failed there: shorter step
    if (f <= f_ + options_.armijo * slope) {
      if (!problem.finish_trial(&g)) continue;  // an unstable equilibrium: shorter step
      last_alpha_ = alpha;
      accept(problem, f, g);
      return OptimizerStatus::MAX_ITERATIONS;
    }
    // the same objective bit for bit: the equilibrium did not move at the statics tolerance, so
    // no shorter step can do better
    if (f == f_) break;
  }
  return_to_current(problem);
  return OptimizerStatus::LINE_SEARCH_FAILED;
}

namespace {

// The Gauss-Newton matrix J^T J + C (C the theta-only terms' PSD Hessians), undamped.
MatX gauss_newton_matrix(ReducedProblem& problem, const MatX& J) {
  return J.transpose() * J + problem.theta_hessian();
}

// Relative damping of the quasi-Newton methods' Gauss-Newton part, adapted like
// Levenberg-Marquardt's: less after a full step was accepted, more after the line search had to
// cut it (the model trusted too far).
double adapt_damping(double mu, double alpha) {
  return alpha >= 1.0 ? std::max(mu / 3.0, 1e-12) : std::min(mu * 4.0, 1e6);
}

// The structured quasi-Newton model of an objective with least-squares terms (Dennis, Gay and
// Welsch's, as in NL2SOL): at each iterate the Gauss-Newton matrix J^T J + C (J through dx/dtheta,
// nq back-substitutions with the factorization statics holds; C the theta-only terms' PSD
// Hessians), plus A, a secant approximation of the residuals' own curvature sum_i r_i
// d2r_i/dtheta2, learnt from the steps: A s = y# with y# = (J+ - J)^T r+. Where the residuals
// vanish at the solution (node targets the object can meet) A goes to zero and the steps become
// Gauss-Newton's, which converge quadratically there where a secant model of the whole Hessian
// converges only superlinearly; where they stay large (a curve the bar cannot take exactly) A
// supplies what Gauss-Newton leaves out. `memory` > 0 builds A from the last `memory` steps only
// (L-BFGS), 0 from every step since the last reset (BFGS).
class StructuredModel {
 public:
  explicit StructuredModel(int memory) : memory_(memory) {}
  void reset() {
    pairs_.clear();
    A_.resize(0, 0);
    pending_ = false;
  }
  /// The step -(J^T J + C + A + mu m I)^-1 g at the problem's current state (m the mean diagonal
  /// of J^T J + C), first taking in the last accepted step (remember) now that J is known here.
  /// Without A where J^T J + C + A + mu m I is not positive definite.
  VecX step(ReducedProblem& problem, const VecX& g, double mu) {
    J_ = problem.residual_jacobian();
    const VecX r = problem.residuals();
    const Index n = g.size();
    if (A_.size() == 0) A_ = MatX::Zero(n, n);
    if (pending_) {
      pending_ = false;
      Pair q{s_, y_, (J_ - J_old_).transpose() * r};
      if (memory_ > 0) {
        pairs_.push_back(std::move(q));
        if (static_cast<int>(pairs_.size()) > memory_) pairs_.pop_front();
        A_.setZero();
        for (const Pair& p : pairs_) update(A_, p);
      } else {
        update(A_, q);
      }
    }
    MatX M = gauss_newton_matrix(problem, J_);
    const double shift = mu * std::max(M.diagonal().mean(), 1e-300);
    M.diagonal().array() += shift;
    Eigen::LDLT<MatX> with_a(M + A_);
    if (with_a.info() == Eigen::Success && with_a.isPositive() && with_a.vectorD().minCoeff() > 0) {
      const VecX p = -with_a.solve(g);
      if (p.allFinite()) return p;
    }
    return -M.ldlt().solve(g);  // A misleads here: Gauss-Newton's step
  }
  /// An accepted step s with gradient change y, from the state step() was called at.
  void remember(const VecX& s, const VecX& y) {
    s_ = s;
    y_ = y;
    J_old_ = J_;
    pending_ = s.dot(y) > 1e-12 * s.norm() * y.norm();
  }

 private:
  struct Pair {
    VecX s, y, ys;  // step, gradient change, structured secant (J+ - J)^T r+
  };
  // Dennis-Gay-Welsch: A sized down to the curvature seen along s, then the symmetric rank-two
  // change that gives A s = y#, scaled by y (the gradient change), which keeps it invariant
  static void update(MatX& A, const Pair& p) {
    const double sy = p.s.dot(p.y);
    if (!(sy > 0)) return;
    const double sAs = p.s.dot(A * p.s);
    if (sAs != 0.0) A *= std::min(1.0, std::abs(p.s.dot(p.ys)) / std::abs(sAs));
    const VecX w = p.ys - A * p.s;
    A += (w * p.y.transpose() + p.y * w.transpose()) / sy - (w.dot(p.s) / (sy * sy)) * (p.y * p.y.transpose());
  }
  int memory_;
  std::deque<Pair> pairs_;
  MatX A_, J_, J_old_;
  VecX s_, y_;
  bool pending_ = false;
};

// What BFGS and L-BFGS share: on objectives with least-squares terms, iterations on the
// structured model (StructuredModel); a step the line search had to cut forgets what was learnt
// (the objective bends faster than the model says, as near a fold of the equilibrium), a failed
// line search retries once from a fresh model, damping adapts as Levenberg-Marquardt's does.
class QuasiNewton : public ThetaOptimizer {
 protected:
  QuasiNewton(const OptimizerOptions& o, int memory)
      : ThetaOptimizer(o), structured_(memory), mu_(o.initial_damping) {}
  static bool has_structure(const ReducedProblem& problem) { return problem.objective().num_residuals() > 0; }
  void reset_structured() {
    structured_.reset();
    mu_ = options_.initial_damping;
    fresh_ = true;
  }
  OptimizerStatus structured_step(ReducedProblem& problem) {
    const VecX theta_old = theta_, g_old = g_;
    const double f_old = f_;
    const OptimizerStatus ls = line_search(problem, structured_.step(problem, g_, mu_));
    if (ls != OptimizerStatus::MAX_ITERATIONS) {
      if (!fresh_) {
        reset_structured();
        return structured_step(problem);
      }
      return ls;
    }
    fresh_ = false;
    mu_ = adapt_damping(mu_, last_alpha_);
    if (last_alpha_ < 1.0)
      structured_.reset();
    else
      structured_.remember(theta_ - theta_old, g_ - g_old);
    return converged(f_old) ? OptimizerStatus::CONVERGED : OptimizerStatus::MAX_ITERATIONS;
  }
  StructuredModel structured_;
  double mu_;           // relative damping of the Gauss-Newton part
  bool fresh_ = true;   // nothing learnt since the model was made
};

// Without least-squares terms (user terms only) the textbook methods, from steepest descent
// scaled so that the largest joint moves by max_step / 4.
class Bfgs final : public QuasiNewton {
 public:
  explicit Bfgs(const OptimizerOptions& o) : QuasiNewton(o, 0) {}
  OptimizerMethod method() const override { return OptimizerMethod::BFGS; }
  void reset_memory() override {
    Hinv_.resize(0, 0);
    reset_structured();
  }
  OptimizerStatus step(ReducedProblem& problem) override {
    if (has_structure(problem)) return structured_step(problem);
    const Index n = theta_.size();
    if (Hinv_.size() == 0) {
      const double gmax = g_.cwiseAbs().maxCoeff();
      Hinv_ = MatX::Identity(n, n) * (gmax > 0 ? 0.25 * options_.max_step / gmax : 1.0);
      first_ = true;
      fresh_ = true;
    }
    const VecX theta_old = theta_, g_old = g_;
    const double f_old = f_;
    const OptimizerStatus ls = line_search(problem, -Hinv_ * g_);
    if (ls != OptimizerStatus::MAX_ITERATIONS) {
      if (!fresh_) {  // retry once from a fresh matrix at this point
        reset_memory();
        return step(problem);
      }
      return ls;
    }
    fresh_ = false;
    const VecX s = theta_ - theta_old, y = g_ - g_old;
    const double sy = s.dot(y);
    if (last_alpha_ < 1.0 && !first_) {
      Hinv_.resize(0, 0);  // the matrix overshot: start again here
    } else if (sy > 1e-12 * s.norm() * y.norm()) {
      if (first_) Hinv_ = MatX::Identity(n, n) * (sy / y.squaredNorm());  // Shanno's scaling
      const double rho = 1.0 / sy;
      const MatX V = MatX::Identity(n, n) - rho * y * s.transpose();
      Hinv_ = V.transpose() * Hinv_ * V + rho * s * s.transpose();
      first_ = false;
    }
    return converged(f_old) ? OptimizerStatus::CONVERGED : OptimizerStatus::MAX_ITERATIONS;
  }

 private:
  MatX Hinv_;
  bool first_ = true;  // the matrix is still the identity guess (rescale it after one step)
};

class Lbfgs final : public QuasiNewton {
 public:
  explicit Lbfgs(const OptimizerOptions& o) : QuasiNewton(o, o.lbfgs_memory) {}
  OptimizerMethod method() const override { return OptimizerMethod::LBFGS; }
  void reset_memory() override {
    s_.clear();
    y_.clear();
    reset_structured();
  }
  OptimizerStatus step(ReducedProblem& problem) override {
    if (has_structure(problem)) return structured_step(problem);
    VecX p;
    if (s_.empty()) {
      const double gmax = g_.cwiseAbs().maxCoeff();
      p = -g_ * (gmax > 0 ? 0.25 * options_.max_step / gmax : 1.0);
    } else {
      // two-loop recursion from the scaled identity
      VecX q = g_;
      std::vector<double> a(s_.size());
      for (int i = static_cast<int>(s_.size()) - 1; i >= 0; --i) {
        const auto k = static_cast<size_t>(i);
        a[k] = s_[k].dot(q) / s_[k].dot(y_[k]);
        q -= a[k] * y_[k];
      }
      q *= s_.back().dot(y_.back()) / y_.back().squaredNorm();
      for (size_t i = 0; i < s_.size(); ++i) {
        const double b = y_[i].dot(q) / s_[i].dot(y_[i]);
        q += (a[i] - b) * s_[i];
      }
      p = -q;
    }
    const VecX theta_old = theta_, g_old = g_;
    const double f_old = f_;
    const OptimizerStatus ls = line_search(problem, p);
    if (ls != OptimizerStatus::MAX_ITERATIONS) {
      if (!fresh_) {  // retry once with no memory at this point
        reset_memory();
        return step(problem);
      }
      return ls;
    }
    fresh_ = false;
    const VecX s = theta_ - theta_old, y = g_ - g_old;
    if (s.dot(y) > 1e-12 * s.norm() * y.norm()) {
      s_.push_back(s);
      y_.push_back(y);
      if (static_cast<int>(s_.size()) > options_.lbfgs_memory) {
        s_.pop_front();
        y_.pop_front();
      }
    }
    return converged(f_old) ? OptimizerStatus::CONVERGED : OptimizerStatus::MAX_ITERATIONS;
  }

 private:
  std::deque<VecX> s_, y_;
};

// Levenberg-Marquardt on the least-squares terms (J from the sensitivity dx/dtheta), with the
// theta-only terms (barriers, smoothness) entering through their PSD Hessian approximations, and
// geodesic acceleration (OptimizerOptions::geodesic_acceleration).
class LevenbergMarquardt final : public ThetaOptimizer {
 public:
  explicit LevenbergMarquardt(const OptimizerOptions& o) : ThetaOptimizer(o) {}
  OptimizerMethod method() const override { return OptimizerMethod::GAUSS_NEWTON; }
  void reset_memory() override {
    mu_ = -1.0;
    nu_ = 2.0;
  }
  OptimizerStatus step(ReducedProblem& problem) override {
    const MatX J = problem.residual_jacobian();
    const MatX H = gauss_newton_matrix(problem, J);
    const Index n = theta_.size();
    if (mu_ < 0) mu_ = options_.initial_damping * std::max(H.diagonal().mean(), 1e-12);
    const double f_old = f_;
    const VecX theta_old = theta_;
    for (int attempt = 0; attempt < options_.max_line_search_steps; ++attempt) {
      MatX A = H;
      A.diagonal().array() += mu_;
      const Eigen::LDLT<MatX> model(A);
      VecX p = -model.solve(g_);
      const double longest = p.cwiseAbs().maxCoeff();
      if (!std::isfinite(longest)) {
        mu_ *= nu_;
        nu_ *= 2.0;
        continue;
      }
      if (longest > options_.max_step) p *= options_.max_step / longest;
      VecX trial = problem.clamp(theta_ + p);
      const VecX step = trial - theta_;
      if (step.cwiseAbs().maxCoeff() == 0.0) {  // clamped away at a bound: damp toward the gradient
        mu_ *= nu_;
        nu_ *= 2.0;
        continue;
      }
      return_to_current(problem);
      // the equilibrium's expansion along the step, offered to the trial's start: used where the
      // step taken is within 1 % of it (ShapeScene::solve_trial), which spares that start its
      // own force evaluations (a 2 cm re-target: 16 % more CPU time without, 2-5 % with)
      PathExpansion expansion;
      if (options_.geodesic_acceleration) trial = accelerated(problem, model, J, step, trial, expansion);
      // predicted decrease of the local quadratic model for the step taken: where the geodesic
      // correction goes against that model, the gain ratio says so and the damping grows (Fig.
      // 5: 21 iterations against 22, and 10 factorizations fewer, than with the Gauss-Newton
      // step's prediction, whose longer steps cost the trial solves more Newton steps)
      const VecX taken = trial - theta_;
      const double predicted = -(g_.dot(taken) + 0.5 * taken.dot(H * taken));
      double f;
      VecX g;
      // an unstable equilibrium counts as a failed solve (found only for a decrease: a rejected
      // trial costs no factorization at its solution)
      const bool solved = problem.evaluate_trial(trial, &f, expansion.acceleration.size() > 0 ? &expansion : nullptr) &&
                          (!(f < f_) || problem.finish_trial(&g, true));
      if (solved && f < f_) {
        const double rho = predicted > 0 ? (f_ - f) / predicted : 0.0;
        accept(problem, f, g);
        // Nielsen's damping update: shrink mu smoothly with the gain ratio
        mu_ *= std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3));
        mu_ = std::max(mu_, 1e-15 * std::max(H.diagonal().mean(), 1e-12));
        nu_ = 2.0;
        (void)n;
        return converged(f_old) ? OptimizerStatus::CONVERGED : OptimizerStatus::MAX_ITERATIONS;
      }
      if (solved && f == f_) break;  // the equilibrium did not move at the statics tolerance
      mu_ *= nu_;
      nu_ *= 2.0;
    }
    (void)theta_old;
    (void)f_old;
    return_to_current(problem);
    // no accepted step: converged only if the gradient itself says so
    mu_ = std::min(mu_, 1e16 * std::max(H.diagonal().mean(), 1e-12));
    return g_.cwiseAbs().maxCoeff() <= options_.gradient_tolerance ? OptimizerStatus::CONVERGED
                                                                    : OptimizerStatus::LINE_SEARCH_FAILED;
  }

 private:
  // trial = theta + v (v = step: the damped Gauss-Newton step, cut to max_step and clamped into
  // the bounds) corrected to theta + v + a / 2 where the correction is small enough; trial itself
  // otherwise. The scene is at the current point. `expansion` gets the equilibrium's along v.
  VecX accelerated(ReducedProblem& problem, const Eigen::LDLT<MatX>& model, const MatX& J, const VecX& step,
                   const VecX& trial, PathExpansion& expansion) {
    if (problem.objective().num_residuals() == 0) return trial;
    const double length = step.norm();  // > 0: the caller's step moves
    const VecX r2 = problem.residual_acceleration(step, &expansion);
    if (r2.size() == 0) return trial;  // no second-order expansion here (see residual_acceleration)
    const VecX a = -model.solve(J.transpose() * r2);
    const double ratio = 2.0 * a.norm() / length;
    VecX out = trial;
    // beyond Transtrum's bound the expansion says little this far out (NaN included); and
    // within max_step only: where the step is already held back to it, Gauss-Newton's as before
    const VecX corrected = step + 0.5 * a;
    if (ratio <= options_.max_acceleration_ratio && corrected.cwiseAbs().maxCoeff() <= options_.max_step) {
      const VecX moved = problem.clamp(theta_ + corrected);
      if ((moved - theta_).cwiseAbs().maxCoeff() > 0.0) out = moved;
    }
    return out;
  }
  double mu_ = -1.0;
  double nu_ = 2.0;
};

}  // namespace

std::unique_ptr<ThetaOptimizer> make_theta_optimizer(const OptimizerOptions& options) {
  std::string why;
  if (!options.is_valid(&why)) throw_invalid("OptimizerOptions: ", why);
  switch (options.method) {
    case OptimizerMethod::BFGS: return std::make_unique<Bfgs>(options);
    case OptimizerMethod::LBFGS: return std::make_unique<Lbfgs>(options);
    case OptimizerMethod::GAUSS_NEWTON: return std::make_unique<LevenbergMarquardt>(options);
    case OptimizerMethod::IPOPT: break;
  }
  throw_invalid("make_theta_optimizer: Ipopt runs through minimize(), not step by step");
}

void fill_result(ReducedProblem& problem, long solves_at_start, long factorizations_at_start, double wall_time,
                 OptimizationResult& r) {
  r.factorizations = problem.scene().factorizations() - factorizations_at_start;
  r.theta = problem.scene().theta();
  r.x = problem.scene().positions();
  r.objective = problem.value();
  r.mean_error = problem.mean_error();
  r.statics_solves = problem.scene().statics_solves() - solves_at_start;
  r.wall_time = wall_time;
}

OptimizationResult minimize(ReducedProblem& problem, ConstRef<VecX> theta_start, const OptimizerOptions& options) {
  std::string why;
  if (!options.is_valid(&why)) throw_invalid("OptimizerOptions: ", why);
  PLIANT_CHECK_SIZE(theta_start.size(), problem.scene().robot().nq(), "minimize: size of theta_start");
  if (!theta_start.allFinite()) throw_invalid("minimize: theta_start is not finite");
  if (options.method == OptimizerMethod::IPOPT) return minimize_with_ipopt(problem, theta_start, options);

  Timer clock;
  const long solves0 = problem.scene().statics_solves(), factorizations0 = problem.scene().factorizations();
  OptimizationResult r;
  auto opt = make_theta_optimizer(options);
  auto finish = [&](OptimizerStatus status, const std::string& message) {
    r.status = status;
    r.message = message;
    if (!problem.confirm_stable()) {  // within the statics tolerance of buckling, seen only now
      r.status = OptimizerStatus::PHYSICS_CHECK_FAILED;
      r.message = "the final equilibrium is unstable: its exact Hessian is not positive definite" +
                  (message.empty() ? std::string() : " (" + message + ")");
    }
    fill_result(problem, solves0, factorizations0, clock.seconds(), r);
    return r;
  };
  if (!opt->start(problem, theta_start))
    return finish(OptimizerStatus::STATICS_FAILED, "statics failed at the start configuration: " +
                                                       problem.scene().last_summary().brief_report());
  r.history.push_back({clock.seconds(), problem.mean_error(), opt->value()});
  const double g0 = opt->gradient().cwiseAbs().maxCoeff();
  for (int it = 0; it < options.max_iterations; ++it) {
    const OptimizerStatus s = opt->step(problem);
    r.iterations = it + 1;
    r.history.push_back({clock.seconds(), problem.mean_error(), opt->value()});
    if (s == OptimizerStatus::CONVERGED) return finish(s, "");
    if (s == OptimizerStatus::LINE_SEARCH_FAILED && opt->gradient().cwiseAbs().maxCoeff() <= 1e-5 * g0)
      return finish(OptimizerStatus::CONVERGED, "no further decrease at the statics tolerance");
    if (s != OptimizerStatus::MAX_ITERATIONS) return finish(s, "no step lowered the objective");
    if (options.error_tolerance > 0 && problem.mean_error() <= options.error_tolerance)
      return finish(OptimizerStatus::CONVERGED, "mean target error below error_tolerance");
    if (clock.seconds() > options.time_limit) return finish(OptimizerStatus::TIME_LIMIT, "");
  }
  return finish(OptimizerStatus::MAX_ITERATIONS, "");
}

}  // namespace pliant
