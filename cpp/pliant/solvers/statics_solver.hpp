#pragma once
/// @file
/// Newton's method for x(theta) = argmin_x E(x): sparse Cholesky, backtracking line search that
/// never accepts an inverting step, warm start, and the factorization at the solution kept.

#include <pliant/linalg/linear_solver.hpp>
#include <pliant/solvers/statics_problem.hpp>

#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

namespace pliant {

/// When the elastic element Hessians are projected to positive semi-definite.
enum class PsdProjection {
  NEVER,   ///< always the exact Hessian (fails where it is indefinite)
  ALWAYS,  ///< always projected (robust far from equilibrium, slower near it)
  AUTO,    ///< exact Hessian; projected for an iteration where the exact one is not positive definite
};

struct StaticsOptions {
  /// Converged when the largest nodal force |f_i| is below relative_tolerance * reference force
  /// (the object's weight; see StaticsProblem::reference_force).
  double relative_tolerance = 1e-6;
  int max_iterations = 50;            ///< Newton iterations
  /// Give up (STAGNATED) when, once the residual is 1000x below its start, the best residual has
  /// not halved over this many iterations: Newton creeping along a flat valley (near buckling,
  /// on the projected Hessian) rarely converges within max_iterations, and a caller probing
  /// trial points wants to know early. 0 disables.
  int stagnation_window = 8;
  int max_line_search_steps = 40;     ///< step halvings before giving up
  double armijo = 1e-4;               ///< sufficient-decrease constant
  PsdProjection projection = PsdProjection::AUTO;
  std::string linear_solver = default_linear_solver();  ///< see make_linear_solver
  /// A warm solve starting where the last one ended takes its first step with the factorization
  /// already held there, when no Hessian-affecting parameter changed (moved targets do not).
  bool reuse_factorization = true;
  /// Chord steps: a solve that does not start where the held factorization was made (e.g. from
  /// a first-order prediction along a path) first steps with that factorization of the exact
  /// Hessian at the earlier state, a back-substitution instead of a factorization per step, at
  /// most chord_steps times and only while each step cuts the largest force by chord_contraction
  /// or more; Newton then goes on (or, converged, factorizes once at the solution for its
  /// stability). They pay for short moves (a continuation piece of 0.02 rad on the default bar:
  /// 9.5 -> 7.0 ms) and cost for long ones (an optimizer's trial steps), where the Hessian
  /// changes too much: off by default; ShapeScene::follow turns them on for its pieces.
  int chord_steps = 0;
  double chord_contraction = 0.15;
  /// Newton's last step with the factorization of the iterate before, instead of a new one,
  /// where the convergence so far says it reaches the tolerance: after a full Newton step cut
  /// the largest force from f' to f, a step with that Hessian leaves about 2 f^2 / f' (quadratic
  /// convergence; taken when that is within the tolerance). Newton goes on as usual where it
  /// does not converge. Fig. 5 on the default bar, off -> on: Levenberg-Marquardt 93 -> 69
  /// factorizations (3.58 -> 3.0 per iteration), BFGS and L-BFGS 75 -> 64; Fig. 4 (the frame)
  /// 41 -> 36 and 40 -> 35.
  bool final_chord_step = true;
  /// Preconditioned Newton steps: a solve that does not start where the held factorization was
  /// made, but holds one of the exact Hessian at an earlier state (the last converged solve's),
  /// solves each Newton system H(x) d = -g by conjugate gradients preconditioned with that
  /// factorization: back-substitutions and products with the assembled H(x) instead of a
  /// factorization per step, the Newton direction to krylov_tolerance relative (inexact
  /// Newton). A step that meets negative curvature, needs more than krylov_iterations, or finds
  /// no descent in the line search falls back to factorizing for the rest of the solve; a
  /// converged solve then factorizes once at the solution (its stability, and the factorization
  /// the sensitivity needs): one factorization per solve (none for a deferred one, see
  /// set_defer_final_factorization). 0 turns them off; they are tried
  /// before chord steps, and only where a factorization costs at least krylov_min_cost.
  int krylov_iterations = 30;
  double krylov_tolerance = 1e-3;
  /// Preconditioned steps are taken only where one factorization costs at least this many
  /// back-substitutions (LinearSolver::factorization_cost, which grows with the mesh): each
  /// conjugate-gradient iteration costs about one, and a step takes 1-30 of them. Measured on
  /// Fig. 5 (Levenberg-Marquardt), on and off: the bar of 93312 tets (cost 193) 37 % less CPU
  /// time, 11664 tets (52) 10 % less; the default bar of 1458 tets (16) 1.64x the CPU time
  /// (1.00 factorizations per iteration against 1.57), the frame of 4320 tets (22, Fig. 4, long
  /// trial moves) 1.58x. 0 takes them at any size; a large value (or krylov_iterations = 0) never.
  double krylov_min_cost = 40.0;
  /// Keep the exact factorizations at two states where one was made (converged solutions,
  /// factorize_exact_hessian) in two factors: a new factorization goes into the factor not in
  /// use, so the one in use (the state the solve started from, when it was kept) survives; take
  /// one back on a return to exactly its state (set_positions there: an
  /// optimizer's rejected trial point, a failed solve, ShapeScene::set_state), which then costs
  /// no factorization and still allows the first-order start. Memory: a second factor, nnz(L)
  /// doubles as CHOLMOD reports it (0.6 MB on the default bar of 1458 tets, 10 MB at 11664 tets,
  /// 180 MB at 93312), a little more for a supernodal one.
  bool keep_factorization = true;
  /// How a scene's solve at new joint angles starts (ShapeScene::solve and the optimizers'
  /// trials, when the scene holds the exact factorization at its current equilibrium): 1, the
  /// first-order prediction x + (dx/dtheta) dtheta (one back-substitution); 2, the second-order
  /// one, plus half the equilibrium's acceleration along dtheta (ShapeScene::path_derivatives:
  /// two force evaluations and a back-substitution more), used where that term is smaller than
  /// the first-order one. The start is then off by O(|dtheta|^3) rather than O(|dtheta|^2): Fig.
  /// 5 on the default bar, Levenberg-Marquardt, 69 -> 55 factorizations (3.0 -> 2.12 per
  /// iteration). ShapeScene::follow's short pieces keep the first-order start. The solver itself
  /// does not read it; set it on the scene's solver (set_options) or at the scene's construction.
  int prediction_order = 2;
  /// An optimizer's accepted trial point takes the factorization Newton made at an iterate x0
  /// before its last step as its own (StaticsSolver::adopt_factorization), instead of assembling
  /// and factorizing the Hessian at the solution, where the steps since converged well: the chord
  /// correction the held factorization gives at the solution, |H0^-1 F(x)|, is at most
  /// adopt_contraction times |x - x0| (x0 is the iterate before the last step, or two before
  /// when the last was a final chord step; the ratio is the contraction of simplified Newton,
  /// which near a solution is about half the relative change of the Hessian from x0 to x).
  /// Measured on the default bar's Fig. 5 trials: 1e-6 to 3e-3, dx/dtheta then off by 1e-5 to
  /// 1e-3 relative. Levenberg-Marquardt adopts (ReducedProblem::finish_trial): Fig. 5 2.12 ->
  /// 1.52 factorizations per iteration, a 2 cm re-target 1.73 -> 1.00, Fig. 4 2.64 -> 2.18.
  /// 0 never adopts.
  double adopt_contraction = 0.05;
  /// @returns false and fills *why when an option is out of range.
  bool is_valid(std::string* why) const;
};

enum class StaticsStatus {
  CONVERGED,
  MAX_ITERATIONS,       ///< not converged within max_iterations
  STAGNATED,            ///< no progress within stagnation_window iterations (see StaticsOptions)
  INTERRUPTED,          ///< the interrupt check (StaticsSolver::set_interrupt) asked to stop
  LINE_SEARCH_FAILED,   ///< no admissible step decreased the energy
  LINEAR_SOLVE_FAILED,  ///< the Hessian could not be factorized even regularised (e.g. unconstrained rigid motion)
  INVALID_START,        ///< the start state is not admissible (inverted element, NaN, wrong size)
  UNSTABLE,             ///< forces balance, but the exact Hessian there is not positive definite
                        ///< (a saddle: an unstable equilibrium, e.g. past buckling); positions kept
};

/// Name of a status ("CONVERGED", ...).
const char* to_string(StaticsStatus s);

struct StaticsSummary {
  StaticsStatus status = StaticsStatus::INVALID_START;
  int iterations = 0;               ///< Newton steps taken
  int factorizations = 0;           ///< numeric factorizations (incl. retries)
  int chord_steps = 0;              ///< of the iterations, those made with an earlier factorization
  int krylov_steps = 0;             ///< of the iterations, those solved by preconditioned conjugate gradients
  int krylov_iterations = 0;        ///< conjugate-gradient iterations of those steps (one back-substitution each)
  double residual = 0.0;            ///< largest nodal force at the returned state (N), free nodes only
  double tolerance = 0.0;           ///< the absolute force tolerance used (N)
  double energy = 0.0;              ///< total energy at the returned state (J)
  double time_seconds = 0.0;        ///< wall time of the whole solve
  double assembly_seconds = 0.0;    ///< gradient and Hessian assembly
  double factorization_seconds = 0.0;
  double linear_solve_seconds = 0.0;
  double line_search_seconds = 0.0;
  bool used_projection = false;     ///< some iteration used the projected Hessian
  std::vector<double> residual_history;  ///< residual at each iterate (N)
  std::string message;
  bool converged() const { return status == StaticsStatus::CONVERGED; }
  /// One line: status, iterations, residual, time.
  std::string brief_report() const;
};

/// Solves one StaticsProblem repeatedly (the problem's terms may change between solves, e.g.
/// moving anchor targets). Not thread-safe: one solver per thread.
class StaticsSolver {
 public:
  /// @throws std::invalid_argument for invalid options.
  explicit StaticsSolver(std::shared_ptr<StaticsProblem> problem, const StaticsOptions& options = {});

  /// Solve from the current positions (the last solution: a warm start; the rest state at first).
  StaticsSummary solve();
  /// Solve from the given #V x 3 start positions (m).
  StaticsSummary solve(ConstRef<MatX3> start);

  /// Current positions, flat 3n (m): the last solution, or the best admissible iterate of a
  /// failed solve. Never NaN.
  const VecX& positions() const { return x_; }
  /// Set the current positions (#V x 3) without solving. @throws std::invalid_argument if not admissible.
  void set_positions(ConstRef<MatX3> positions);

  /// Hold nodes at prescribed positions (Dirichlet conditions); replaces any previous set.
  /// @param[in] nodes k node indices. @param[in] positions k x 3 (m).
  void set_fixed_nodes(ConstRef<VecXi> nodes, ConstRef<MatX3> positions);
  void clear_fixed_nodes();
  const VecXi& fixed_nodes() const { return fixed_nodes_; }

  const StaticsOptions& options() const { return options_; }
  void set_options(const StaticsOptions& options);
  /// A check called before each Newton iteration (from the solving thread); when it returns true
  /// the solve ends as INTERRUPTED, a failure like any other. Empty: never interrupted. Lets
  /// the interactive controller give up a long solve when the user has moved on.
  void set_interrupt(std::function<bool()> interrupt) { interrupt_ = std::move(interrupt); }
  /// While set, a solve that converges does not factorize the Hessian at its solution: an
  /// optimizer's trial point that its line search then rejects never needs it. The stability
  /// check goes with it: such a CONVERGED state may be an unstable equilibrium until
  /// factorize_exact_hessian() says it is not (the sensitivity and the adjoint call it).
  void set_defer_final_factorization(bool defer) { defer_final_ = defer; }
  bool defers_final_factorization() const { return defer_final_; }
  /// After a deferred converged solve (set_defer_final_factorization) whose last step was taken
  /// with a factorization of the exact Hessian made by that solve at an iterate x0: take that
  /// factorization as the one at positions() when the chord correction there is small,
  /// |H(x0)^-1 F(x)| <= StaticsOptions::adopt_contraction |x - x0|. It then stands for the
  /// Hessian at the solution, as the last iterate's stiffness does in incremental FE codes: its
  /// positive definiteness for the equilibrium's stability, its back-substitutions for dx/dtheta.
  /// One back-substitution; no assembly, no factorization. @returns whether it was adopted.
  bool adopt_factorization();
  /// The contraction the last adopt_factorization call measured (NaN if it had nothing to adopt).
  double last_adoption_contraction() const { return adoption_contraction_; }
  /// While set (an optimizer's run, see ReducedProblem), an adopted factorization counts as the
  /// exact one at its state; otherwise has_exact_factorization() is false for it, and
  /// factorize_exact_hessian() makes the exact one.
  void set_accept_adopted(bool accept) { accept_adopted_ = accept; }
  bool accepts_adopted() const { return accept_adopted_; }
  /// The held factorization was adopted (not made at positions()).
  bool factorization_adopted() const { return adopted_ && factor_current_; }
  StaticsProblem& problem() { return *problem_; }
  const StaticsProblem& problem() const { return *problem_; }
  const LinearSolver& linear_solver() const { return *linear_; }
  /// Numeric factorizations this solver has made, solves and factorize_exact_hessian together
  /// (a failed attempt counts: it costs as much).
  long total_factorizations() const { return total_factorizations_; }

  /// The energy gradient at positions() as the last solve evaluated it (fixed nodes' rows zero),
  /// or empty once the positions or fixed nodes were set since. It is that solve's terms' gradient:
  /// a caller that changed a term since (moved anchor targets, a material) must not use it.
  const VecX& last_gradient() const { return last_gradient_; }
  /// Whether the held factorization is of the exact Hessian at positions() (true after a
  /// converged solve whose last iterate did not need projection or regularisation), or an
  /// adopted one while the solver accepts those (set_accept_adopted).
  bool has_exact_factorization() const;
  /// Make sure the exact Hessian at positions() is factorized (assembling and factorizing only
  /// when it is not already; an adopted one is enough while accepted). @returns false when it is
  /// not positive definite.
  bool factorize_exact_hessian();
  /// Solve H y = rhs (rhs 3n x k) with the factorization at positions() (an adopted one, if that
  /// is what is held); rows of fixed nodes are zero in the result. @pre has_exact_factorization()
  /// or factorize_exact_hessian() succeeded.
  MatX solve_with_hessian(ConstRef<MatX> rhs) const;
  /// The last assembled Hessian (upper triangle, fixed-node rows and columns replaced by identity):
  /// that of the last factorization, except after preconditioned steps of a solve that did not
  /// converge, and after a return to a kept factorization's state (keep_factorization), whose
  /// matrix is not kept: use solve_with_hessian, not this, for the Hessian at positions().
  const SparseMatrix& hessian() const { return problem_->assembler().matrix(); }

 private:
  void ensure_pattern();
  void apply_fixed(VecX& g) const;
  void apply_fixed_to_matrix();
  bool factorize_current(const VecX& x, bool project, StaticsSummary& s, bool* exact);
  bool factorize_assembled();  // the assembled matrix, counted; never over a kept factorization
  // keep the exact factorization linear_ holds at x_ (StaticsOptions::keep_factorization)
  void keep_factorization();
  // nothing kept any more, and no second factor (its analysis or rows may be stale)
  void forget_kept();
  // x_ moved: the factorization is no longer at x_, unless one kept is x_'s
  void moved();
  /// d ~ -H(x)^-1 g by conjugate gradients preconditioned with the held factorization, H(x)
  /// assembled here. False (d unusable) on negative curvature or no convergence within the limit.
  bool preconditioned_newton_step(const VecX& x, const VecX& g, VecX& d, StaticsSummary& s);
  double max_nodal_force(const VecX& g) const;

  std::shared_ptr<StaticsProblem> problem_;
  StaticsOptions options_;
  std::unique_ptr<LinearSolver> linear_;
  int analyzed_version_ = -1;
  VecX x_;
  VecXi fixed_nodes_;
  MatX3 fixed_positions_;
  std::vector<char> dof_fixed_;
  std::vector<int> fixed_offdiag_idx_, fixed_diag_idx_, diag_idx_;
  int fixed_version_ = -1;
  std::uint64_t factor_revision_ = 0;
  bool factor_exact_ = false;
  bool defer_final_ = false;  // see set_defer_final_factorization
  bool accept_adopted_ = false;  // see set_accept_adopted
  bool adopted_ = false;         // linear_ holds an adopted factorization (see adopt_factorization)
  // the last solve converged deferred, its last step taken with the exact factorization made at
  // factored_x_, which linear_ still holds
  bool adoptable_ = false;
  VecX factored_x_;  // where the last factorization of a solve's iterate was made
  double adoption_contraction_ = std::numeric_limits<double>::quiet_NaN();
  // the held factorization is of the exact Hessian at some earlier state, with today's pattern,
  // fixed nodes and Hessian-affecting parameters: a basis for chord steps
  bool chord_basis_ = false;
  std::uint64_t chord_revision_ = 0;
  bool factor_current_ = false;
  // StaticsOptions::keep_factorization: which state's exact Hessian a factor holds, if kept
  struct Kept {
    bool valid = false;
    bool adopted = false;  // see adopt_factorization
    VecX x;
    std::uint64_t revision = 0;
  };
  std::unique_ptr<LinearSolver> spare_;  // the second factor, analysed like linear_
  Kept kept_, spare_kept_;               // what linear_ and spare_ hold
  std::function<bool()> interrupt_;
  long total_factorizations_ = 0;
  VecX last_gradient_;  // see last_gradient()
};

}  // namespace pliant
