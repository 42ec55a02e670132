#include "optimizer.hpp"

#include <pliant/common/errors.hpp>
#include <pliant/common/timer.hpp>
#include <pliant/control/ipopt_optimizer.hpp>

#include <Eigen/Cholesky>
#include <cmath>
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

// The Gauss-Newton model J^T J + (theta-only PSD terms) + mu I at the current point, for the
// quasi-Newton methods' initial matrix: near buckling the reduced objective's curvature spans
// many orders of magnitude, and a scaled identity needs far more iterations (each a statics
// solve near a fold) to learn it than one Jacobian (nq back-substitutions) costs. Empty when the
// objective has no least-squares part (user terms only): the methods then start from a scaled
// identity, as textbook BFGS does.
MatX gauss_newton_model(ReducedProblem& problem, double relative_damping) {
  if (problem.objective().num_residuals() == 0) return MatX();
  const MatX J = problem.residual_jacobian();
  MatX H = J.transpose() * J + problem.theta_hessian();
  const double mu = relative_damping * std::max(H.diagonal().mean(), 1e-300);
  H.diagonal().array() += mu;
  return H;
}

// Relative damping of that model, adapted like Levenberg-Marquardt's: less after a full step
// was accepted, more after the line search had to cut it (the model trusted too far).
double adapt_damping(double mu, double alpha) {
  return alpha >= 1.0 ? std::max(mu / 3.0, 1e-12) : std::min(mu * 4.0, 1e6);
}

class Bfgs final : public ThetaOptimizer {
 public:
  explicit Bfgs(const OptimizerOptions& o) : ThetaOptimizer(o) {}
  OptimizerMethod method() const override { return OptimizerMethod::BFGS; }
  void reset_memory() override {
    Hinv_.resize(0, 0);
    mu_ = options_.initial_damping;
  }
  OptimizerStatus step(ReducedProblem& problem) override {
    const Index n = theta_.size();
    if (Hinv_.size() == 0) {
      // start from the inverse Gauss-Newton model, else steepest descent scaled so the largest
      // joint moves by max_step / 4
      const MatX H0 = gauss_newton_model(problem, mu_);
      if (H0.size() > 0) {
        Hinv_ = H0.ldlt().solve(MatX::Identity(n, n));
        first_ = false;  // no Shanno rescaling: the model already has the right scale
      } else {
        const double gmax = g_.cwiseAbs().maxCoeff();
        Hinv_ = MatX::Identity(n, n) * (gmax > 0 ? 0.25 * options_.max_step / gmax : 1.0);
        first_ = true;
      }
      fresh_ = true;
    }
    const VecX theta_old = theta_, g_old = g_;
    const double f_old = f_;
    const OptimizerStatus ls = line_search(problem, -Hinv_ * g_);
    if (ls != OptimizerStatus::MAX_ITERATIONS) {
      if (!fresh_) {  // retry once from a fresh model at this point
        reset_memory();
        return step(problem);
      }
      return ls;
    }
    fresh_ = false;
    mu_ = adapt_damping(mu_, last_alpha_);
    const VecX s = theta_ - theta_old, y = g_ - g_old;
    const double sy = s.dot(y);
    if (last_alpha_ < 1.0 && !first_) {
      // the model overshot (the objective bends faster than it predicts, as it does near a
      // fold of the equilibrium): make a fresh Gauss-Newton model here instead of a secant update
      Hinv_.resize(0, 0);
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
  double mu_ = 1e-3;    // relative damping of the Gauss-Newton model
  bool first_ = true;   // the matrix is still the identity guess (rescale it after one step)
  bool fresh_ = false;  // no update since the matrix was made
};

class Lbfgs final : public ThetaOptimizer {
 public:
  explicit Lbfgs(const OptimizerOptions& o) : ThetaOptimizer(o) {}
  OptimizerMethod method() const override { return OptimizerMethod::LBFGS; }
  void reset_memory() override {
    s_.clear();
    y_.clear();
    have_model_ = false;
    fresh_ = true;
    mu_ = options_.initial_damping;
  }
  OptimizerStatus step(ReducedProblem& problem) override {
    if (!have_model_) {
      // the initial matrix of the recursion: the Gauss-Newton model where the memory started
      const MatX H0 = gauss_newton_model(problem, mu_);
      model_ok_ = H0.size() > 0;
      if (model_ok_) model_.compute(H0);
      have_model_ = true;
    }
    VecX p;
    if (s_.empty() && !model_ok_) {
      const double gmax = g_.cwiseAbs().maxCoeff();
      p = -g_ * (gmax > 0 ? 0.25 * options_.max_step / gmax : 1.0);
    } else {
      // two-loop recursion
      VecX q = g_;
      std::vector<double> a(s_.size());
      for (int i = static_cast<int>(s_.size()) - 1; i >= 0; --i) {
        a[static_cast<size_t>(i)] = s_[static_cast<size_t>(i)].dot(q) / s_[static_cast<size_t>(i)].dot(y_[static_cast<size_t>(i)]);
        q -= a[static_cast<size_t>(i)] * y_[static_cast<size_t>(i)];
      }
      if (model_ok_)
        q = model_.solve(q);
      else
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
      if (!fresh_) {  // retry once from a fresh model at this point
        reset_memory();
        return step(problem);
      }
      return ls;
    }
    fresh_ = false;
    mu_ = adapt_damping(mu_, last_alpha_);
    const VecX s = theta_ - theta_old, y = g_ - g_old;
    if (last_alpha_ < 1.0 && model_ok_) {
      // the model overshot (the objective bends faster than it predicts, as near a fold of the
      // equilibrium): start again from a fresh Gauss-Newton model here
      s_.clear();
      y_.clear();
      have_model_ = false;
    } else if (s.dot(y) > 1e-12 * s.norm() * y.norm()) {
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
  Eigen::LDLT<MatX> model_;
  double mu_ = 1e-3;  // relative damping of the Gauss-Newton model
  bool have_model_ = false, model_ok_ = false;
  bool fresh_ = true;  // the model was made at this point and nothing was learnt since
};

// Levenberg-Marquardt on the least-squares terms (J from the sensitivity dx/dtheta), with the
// theta-only terms (barriers, smoothness) entering through their PSD Hessian approximations.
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
    MatX H = J.transpose() * J + problem.theta_hessian();
    const Index n = theta_.size();
    if (mu_ < 0) mu_ = options_.initial_damping * std::max(H.diagonal().mean(), 1e-12);
    const double f_old = f_;
    const VecX theta_old = theta_;
    for (int attempt = 0; attempt < options_.max_line_search_steps; ++attempt) {
      MatX A = H;
      A.diagonal().array() += mu_;
      VecX p = -A.ldlt().solve(g_);
      const double longest = p.cwiseAbs().maxCoeff();
      if (!std::isfinite(longest)) {
        mu_ *= nu_;
        nu_ *= 2.0;
        continue;
      }
      if (longest > options_.max_step) p *= options_.max_step / longest;
      const VecX trial = problem.clamp(theta_ + p);
      const VecX step = trial - theta_;
      if (step.cwiseAbs().maxCoeff() == 0.0) {  // clamped away at a bound: damp toward the gradient
        mu_ *= nu_;
        nu_ *= 2.0;
        continue;
      }
      double f;
      VecX g;
      // predicted decrease of the local quadratic model
      const double predicted = -(g_.dot(step) + 0.5 * step.dot(H * step));
      return_to_current(problem);
      // an unstable equilibrium counts as a failed solve (found only for a decrease: a rejected
      // trial costs no factorization at its solution)
      const bool solved = problem.evaluate_trial(trial, &f) && (!(f < f_) || problem.finish_trial(&g));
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
