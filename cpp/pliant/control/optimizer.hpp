#pragma once
/// @file
/// Optimizers over the joint angles: in-house BFGS and L-BFGS with a projected backtracking line
/// search (the paper's quasi-Newton; on objectives with least-squares terms on a structured
/// model, the Gauss-Newton matrix at each iterate plus a secant model of the rest, see
/// optimizer.cpp), Levenberg-Marquardt on the sensitivity Jacobian, and Ipopt (see
/// ipopt_optimizer.hpp). All return an OptimizationResult.

#include <pliant/control/reduced_problem.hpp>

#include <deque>
#include <limits>
#include <memory>
#include <string>
#include <vector>

namespace pliant {

enum class OptimizerMethod { BFGS, LBFGS, GAUSS_NEWTON, IPOPT };
const char* to_string(OptimizerMethod m);
/// "bfgs", "lbfgs", "gauss_newton" (or "lm"), "ipopt". @throws std::invalid_argument.
OptimizerMethod optimizer_method_from_string(const std::string& name);

struct OptimizerOptions {
  OptimizerMethod method = OptimizerMethod::LBFGS;
  int max_iterations = 200;
  double gradient_tolerance = 1e-10;    ///< stop when |dO/dtheta|_inf falls below
  double relative_tolerance = 1e-9;     ///< stop when an iteration lowers O by less than this fraction
  double error_tolerance = 0.0;         ///< stop when the mean target error (m) falls below
  /// Seconds a whole minimize() (Ipopt included) may take before it ends as TIME_LIMIT with the
  /// best point found: a run gone astray is reported rather than left running (2 minutes; the
  /// default bar's Fig. 5 takes 0.2 s). Infinity disables. Step-by-step use (the controller) has none.
  double time_limit = 120.0;
  double max_step = 0.2;                ///< largest joint change of one iteration (rad)
  int lbfgs_memory = 8;                 ///< steps L-BFGS learns its model from
  int max_line_search_steps = 20;
  double armijo = 1e-4;
  /// Levenberg-Marquardt mu (and the quasi-Newton methods' damping of their Gauss-Newton part),
  /// relative to the mean diagonal of J^T J, at the start and after each restart. The damping
  /// only shrinks by a factor per accepted step, so a start too high holds the first ten or so
  /// steps back. From 1e-3 to 2e-4 (the same final errors): Fig. 5 Levenberg-Marquardt 28 -> 23
  /// iterations, BFGS and L-BFGS 33 -> 17-18, Fig. 5 on 11664 tets 29 -> 28, a 2 cm re-target
  /// 14 -> 12, Fig. 4 10 -> 10. Lower starts win some cases and lose others (1e-4: Fig. 4 8, but
  /// 11664 tets 30 with 7 more rejected trials); much lower overshoots (1e-7: Fig. 5 49).
  double initial_damping = 2e-4;
  /// Levenberg-Marquardt with geodesic acceleration (Transtrum and Sethna, "Improvements to the
  /// Levenberg-Marquardt algorithm for nonlinear least-squares minimization", 2012): each step v
  /// gets the second-order correction a/2, a = -(J^T J + C + mu m I)^-1 J^T r'' with r'' the
  /// residuals' second derivative along v, so the step follows the curved valley a Gauss-Newton
  /// step leaves (the residuals' curvature along v, which the linear model lacks). r'' comes from
  /// the equilibrium path's own second-order expansion (ReducedProblem::residual_acceleration: two
  /// force evaluations and a back-substitution, no statics solve), whose expansion the trial's
  /// second-order start then reuses where the correction is small. Measured on the default bar:
  /// Fig. 5 29 -> 21 iterations (44 -> 33 factorizations, about 20 % less CPU time), Fig. 4
  /// 11 -> 9 (24 -> 21), the 2 cm re-target 11 -> 11 (the same CPU time within 5 %); twenty node
  /// and centre-line problems 1087 -> 765 iterations, two that ran out of 200 iterations creeping
  /// along such a valley (gain ratio 0.6 at every step) converging in 20 and 171, two others 1.6x
  /// slower. Not taken where a term's residuals can only be evaluated at the scene's own state
  /// (a stability barrier in the objective; ObjectiveTerm::residuals_at_any_state).
  bool geodesic_acceleration = true;
  /// The correction is taken where 2 |a| / |v| is at most this (Transtrum's alpha) and the
  /// corrected step stays within max_step: beyond it the quadratic expansion says little so far
  /// out, and the step stays Gauss-Newton's.
  double max_acceleration_ratio = 0.75;
  bool is_valid(std::string* why) const;
};

/// PHYSICS_CHECK_FAILED: the optimizer converged, but the state fails the physics check a caller
/// made of it (pliant.scenes.Scene.validate: grips slipping, a limit or a collision violated); or,
/// whatever the optimizer's status, minimize's own: the exact Hessian at the final state is not
/// positive definite (its accepted trial was certified by an adopted factorization, see ReducedProblem).
enum class OptimizerStatus {
  CONVERGED,
  MAX_ITERATIONS,
  TIME_LIMIT,
  LINE_SEARCH_FAILED,
  STATICS_FAILED,
  FAILED,
  PHYSICS_CHECK_FAILED
};
const char* to_string(OptimizerStatus s);

struct HistoryEntry {
  double time = 0.0;       ///< seconds since the start
  double error = 0.0;      ///< mean target error (m), NaN without targets
  double objective = 0.0;
};

struct OptimizationResult {
  VecX theta;              ///< best joint angles found (within the limits)
  VecX x;                  ///< the equilibrium at theta (flat 3n, m)
  double objective = 0.0;
  double mean_error = 0.0; ///< mean target error (m)
  double mean_error_mm() const { return 1e3 * mean_error; }
  int iterations = 0;
  long statics_solves = 0;
  long factorizations = 0; ///< numeric factorizations of the statics Hessian (solves and sensitivities)
  double wall_time = 0.0;  ///< seconds
  OptimizerStatus status = OptimizerStatus::FAILED;
  std::string message;
  std::vector<HistoryEntry> history;  ///< one entry at the start and after every iteration
  std::string brief_report() const;
};

/// One optimizer, usable step by step (the interactive controller) or to convergence.
class ThetaOptimizer {
 public:
  virtual ~ThetaOptimizer() = default;
  virtual OptimizerMethod method() const = 0;
  /// Evaluate at theta (clamped to the limits) and reset the method's memory.
  /// @returns false when statics fails at theta.
  virtual bool start(ReducedProblem& problem, ConstRef<VecX> theta);
  /// One iteration. CONVERGED when a stopping test holds, FAILED-like statuses on failure, and
  /// MAX_ITERATIONS to mean "made progress, not converged yet".
  virtual OptimizerStatus step(ReducedProblem& problem) = 0;
  /// Forget curvature information (after the objective changed), keeping the current point.
  virtual void reset_memory() {}
  const VecX& theta() const { return theta_; }
  double value() const { return f_; }
  const VecX& gradient() const { return g_; }
  /// Re-evaluate value and gradient at the current point (after the objective changed).
  bool refresh(ReducedProblem& problem);

 protected:
  explicit ThetaOptimizer(const OptimizerOptions& options) : options_(options) {}
  /// Backtracking along p from theta_ (projected onto the limits); updates theta_, f_, g_.
  OptimizerStatus line_search(ReducedProblem& problem, const VecX& p);
  bool converged(double f_before) const;
  /// Put the scene back at the current point (theta_, x_) exactly.
  void return_to_current(ReducedProblem& problem) const { problem.scene().set_state(theta_, x_); }
  /// Record the scene's state as the current point.
  void accept(ReducedProblem& problem, double f, const VecX& g) {
    theta_ = problem.scene().theta();
    x_ = problem.scene().positions();
    f_ = f;
    g_ = g;
  }
  OptimizerOptions options_;
  VecX theta_, g_, x_;
  double f_ = 0.0;
  double last_alpha_ = 1.0;  ///< step fraction the last line search accepted
};

/// Create an in-house optimizer (BFGS, LBFGS or GAUSS_NEWTON).
std::unique_ptr<ThetaOptimizer> make_theta_optimizer(const OptimizerOptions& options);

/// Fill r's state fields (theta, x, objective, error, statics solves, wall time) from the scene.
void fill_result(ReducedProblem& problem, long solves_at_start, long factorizations_at_start, double wall_time,
                 OptimizationResult& r);

/// Minimise from theta_start to convergence with the chosen method (Ipopt included).
OptimizationResult minimize(ReducedProblem& problem, ConstRef<VecX> theta_start, const OptimizerOptions& options);

}  // namespace pliant
