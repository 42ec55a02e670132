#pragma once
/// @file
/// A robot holding an elastic object: statics x(theta), the sensitivity dx/dtheta and the adjoint.

#include <pliant/control/grip_coupling.hpp>
#include <pliant/control/scene_parameters.hpp>
#include <pliant/energies/gravity_energy.hpp>
#include <pliant/energies/neo_hookean_energy.hpp>
#include <pliant/solvers/stability.hpp>
#include <pliant/solvers/statics_solver.hpp>

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace pliant {

/// One move of a scene along a joint path (ShapeScene::follow).
struct PathStepSummary {
  StaticsSummary statics;       ///< the last statics solve
  int pieces = 0;               ///< continuation pieces solved
  bool reached = false;         ///< the scene is at the requested theta (else at the last piece reached)
  /// Largest node distance (m) between the first-order prediction x + dx/dtheta dtheta of a piece
  /// and the equilibrium found: micrometres on a smooth branch, centimetres when the object
  /// snapped through to another equilibrium.
  double max_correction = 0.0;
};

/// How the equilibrium moves when the joints move along a direction dtheta (ShapeScene::path_derivatives):
/// x(theta + t dtheta) = x + t velocity + t^2/2 acceleration + O(t^3).
struct EquilibriumPath {
  VecX velocity;      ///< dx/dt = (dx/dtheta) dtheta (flat 3n, m per unit t)
  VecX acceleration;  ///< d2x/dt2 at t = 0 (flat 3n)
};

/// The equilibrium's second derivative along a joint step, computed at joint angles theta
/// (ShapeScene::path_derivatives(dtheta).acceleration), offered to a trial's second-order start
/// (ShapeScene::solve_trial).
struct PathExpansion {
  VecX theta;         ///< the scene's joint angles where it was computed
  VecX dtheta;        ///< the step it is along
  VecX acceleration;  ///< flat 3n
};

/// A stable equilibrium at the scene's joint angles (ShapeScene::find_equilibria).
struct Equilibrium {
  VecX x;                 ///< flat 3n positions (m)
  double energy = 0.0;    ///< total energy (J)
  double margin = 0.0;    ///< softest-mode eigenvalue (1/s^2), see solvers/stability.hpp
};

/// Robot + elastic object + grips + reference configuration theta0. The object's pose for joint
/// angles theta is the equilibrium x(theta) of elastic energy, gravity and grip springs.
///
/// A scene always holds a consistent converged state (theta, x): a statics solve that fails
/// leaves the previous state in place and reports the failure in its summary.
class ShapeScene {
 public:
  /// @param[in] grip_stiffness K (N/m) of the grip springs.
  /// @param[in] theta0 the reference configuration (rad), within the joint limits.
  ShapeScene(std::shared_ptr<const RobotModel> robot, std::shared_ptr<const TetMesh> mesh, const Material& material,
             const Vec3& gravity, double grip_stiffness, ConstRef<VecX> theta0, const StaticsOptions& options = {});
  /// An object of several materials: one per region of the mesh (TetMesh::element_regions).
  ShapeScene(std::shared_ptr<const RobotModel> robot, std::shared_ptr<const TetMesh> mesh,
             std::vector<Material> materials, const Vec3& gravity, double grip_stiffness, ConstRef<VecX> theta0,
             const StaticsOptions& options = {});

  /// Grip nodes with `link` (their rest positions are taken as held at theta0). Before the first solve.
  void add_grip(const std::string& name, int link, ConstRef<VecXi> nodes);

  /// Solve statics at theta, warm-started from the current state; if Newton fails from there
  /// and `continuation` is set, retry by continuation (theta reached in 2, 4, 8, 16 equal steps
  /// from the current state). On failure the previous state is kept. Optimizers probing trial
  /// points pass continuation = false: a failed trial is cheaper to replace by a shorter step
  /// than to rescue (up to 30 more solves). @throws std::invalid_argument when theta has the
  /// wrong size or is not finite.
  StaticsSummary solve(ConstRef<VecX> theta, bool continuation = true);
  /// An optimizer's trial point: solve(theta, false), but a converged solve does not factorize
  /// the Hessian at its solution (StaticsSolver::set_defer_final_factorization), which a trial
  /// the line search rejects never needs. So CONVERGED does not yet say the equilibrium is
  /// stable: check_stable() does, for a trial that is accepted. `expansion`, if given (the
  /// equilibrium's acceleration along the step before a geodesic correction), stands in for the
  /// second-order start's own along theta - theta() (two force evaluations and a
  /// back-substitution less) where it was computed at theta() and along a step within 1 % of
  /// theta - theta() (its cross term then about 1 % of the second-order term); otherwise, or
  /// where it is not finite or of the wrong size, it is not used.
  StaticsSummary solve_trial(ConstRef<VecX> theta, const PathExpansion* expansion = nullptr);
  /// Factorizes the exact Hessian at the current state unless that is held; false when it is not
  /// positive definite (an unstable equilibrium, which only solve_trial leaves as the state).
  /// With `adopt`, while the solver accepts adopted factorizations (an optimizer's run, see
  /// ReducedProblem), a trial whose last Newton step converged well takes the factorization made
  /// before that step instead (StaticsSolver::adopt_factorization): no assembly, no factorization.
  bool check_stable(bool adopt = false);
  /// The rest state solved at theta0 (the first solve); also resets to it later.
  StaticsSummary solve_reference();
  /// Solve statics at theta with Newton started from x_guess instead of the current state, e.g.
  /// the equilibrium of a coarser mesh of the same object interpolated onto this one (much
  /// cheaper than continuation from the rest state on a fine mesh). No continuation; on failure
  /// the previous state is kept. @throws std::invalid_argument for wrong sizes, non-finite
  /// values or a guess that inverts an element.
  StaticsSummary solve_from_guess(ConstRef<VecX> theta, ConstRef<VecX> x_guess);

  /// Return to a state (theta, x) this scene converged to before, exactly: x(theta) can have
  /// several equilibria (a buckled bar), so re-solving at theta from elsewhere is not the same.
  /// No solve is done; the factorization is rebuilt lazily. @pre x is an equilibrium at theta.
  void set_state(ConstRef<VecX> theta, ConstRef<VecX> x);
  const VecX& theta() const { return theta_; }
  const VecX& theta0() const { return theta0_; }
  /// Flat 3n positions of the current state (m).
  const VecX& positions() const { return x_; }
  bool solved() const { return solved_; }

  /// Move along the straight joint path from the current theta to `theta` by continuation:
  /// pieces no longer than max_piece (rad, per joint), each started from the first-order
  /// prediction x + dx/dtheta dtheta (one back-substitution) and corrected by Newton, so the
  /// object stays on the branch it is on, as the real one does when moved along that path. A
  /// piece that fails is retried by ShapeScene::solve's continuation; if that fails too the scene
  /// stays at the last piece reached (reached = false). @throws as solve.
  PathStepSummary follow(ConstRef<VecX> theta, double max_piece);

  /// The softest modes at the current state (see solvers/stability.hpp): options.count
  /// eigenvalues (1/s^2) and mass-normalised mode shapes, from the factorization Newton holds.
  ModeAnalysis lowest_modes(const ModeOptions& options = {});
  /// The softest eigenvalue lambda_min of H v = lambda M v at the current state (1/s^2): the
  /// stability margin, zero at buckling. 0 if the Hessian is not positive definite there.
  double stability_margin();
  /// Other stable equilibria at the current theta: the state perturbed along each of the
  /// `modes` softest modes, both ways, by each amplitude (m, largest node displacement), and
  /// re-solved by Newton. Returns the distinct equilibria found (those differing by more than
  /// `distinct` m at some node), the current one first. The scene's state is not changed.
  std::vector<Equilibrium> find_equilibria(int modes = 3, const std::vector<double>& amplitudes = {0.01, 0.03, 0.1},
                                           double distinct = 1e-3);

  /// An independent scene with the same robot, object, material, gravity, grip stiffness,
  /// grips and statics options, at this scene's state (unsolved if this one is): for a second
  /// thread, e.g. the interactive controller's path.
  std::unique_ptr<ShapeScene> twin() const;

  /// dx/dtheta (3n x nq) at the current state: H^-1 dF/dtheta, nq back-substitutions with the
  /// factorization Newton holds at the solution (factorizing only if it holds none); asked for
  /// again at the same state, the one computed there.
  MatX sensitivity();
  /// (dF/dtheta)^T H^-1 g: the theta-gradient that a force-free state adds to an objective
  /// whose x-gradient is g (size 3n), i.e. the adjoint term of dO/dtheta. One back-substitution
  /// (with an adopted factorization, see StaticsSolver::adopt_factorization, off as dx/dtheta is).
  VecX adjoint(ConstRef<VecX> g);
  /// The velocity and acceleration of the equilibrium along theta + t dtheta at t = 0, without a
  /// statics solve. Differentiating F(x(t), theta + t dtheta) = 0 twice gives H a = Phi''(0),
  /// Phi(t) = F(x + t v, theta + t dtheta) the out-of-balance force along the first-order path
  /// (F = -dE/dx, H = dE2/dx2); Phi''(0) by central differences of step h (in t): two force
  /// evaluations, a third unless the state was reached by a solve (whose force there is kept),
  /// and one back-substitution with the factorization held there, one more for the velocity
  /// unless dx/dtheta was computed at this state. Accurate to O(h^2) relative; the force left at the solution cancels. Where
  /// solves at new joint angles start (StaticsOptions::prediction_order). h is halved (up to ten
  /// times) while x +- h v would invert an element. @throws std::invalid_argument for a wrong
  /// size, a non-finite dtheta or h <= 0, std::logic_error unsolved, std::runtime_error where
  /// the Hessian is not positive definite or no h keeps the elements uninverted. The state is unchanged.
  EquilibriumPath path_derivatives(ConstRef<VecX> dtheta, double h = 0.1);
  /// Central finite differences of x(theta) with step h (rad): 2 nq statics solves; the
  /// state is restored afterwards. The reference the analytic sensitivity is tested against.
  MatX finite_difference_sensitivity(double h = 1e-6);

  /// The model parameters in use: each region's material, grip stiffness K and each grip's rigid offset.
  SceneParameters parameters() const;
  /// Change the model parameters and re-solve statics at the current theta, started from the
  /// first-order prediction x + dx/dp dp when the factorization at the current state is held (one
  /// back-substitution), else from x; the equilibrium moves with the parameters. On failure the
  /// previous parameters and state are restored and the summary says why. An unsolved scene is
  /// solved at theta0. @throws std::invalid_argument for invalid parameters or a wrong number of offsets.
  StaticsSummary set_parameters(const SceneParameters& parameters);
  /// @throws std::invalid_argument, naming `who`, for invalid parameters or ones that do not fit
  /// this scene (an offset per grip, a material per region). Reads nothing a solve changes.
  void check_parameters(const SceneParameters& parameters, const char* who) const;
  /// Names of the columns of parameter_sensitivity (see scene_parameter_names).
  std::vector<std::string> parameter_names() const;
  /// dF/dp (3n x (3 #regions + 1 + 3 #grips)) at the current state, F = -dE/dx, p in
  /// SceneParameters::to_vector order. Analytic: the elastic energy is linear in each region's Lame
  /// parameters (chained through mu(E, nu) and lambda(E, nu)), gravity in each region's rho, the
  /// springs in K; an offset moves the targets by R_e o.
  MatX parameter_force_jacobian();
  /// dx/dp = H^-1 dF/dp (3n x (3 #regions + 1 + 3 #grips)): one back-substitution per parameter
  /// with the factorization Newton holds at the solution (factorizing only if it holds none).
  MatX parameter_sensitivity();
  /// Central differences of x(p): parameter k stepped by +-h times its scale (E, rho, K: their
  /// value, or 1 for rho = 0; nu and the offsets: 1), two statics solves per parameter; the state
  /// and parameters are restored afterwards. The reference parameter_sensitivity is tested against.
  MatX finite_difference_parameter_sensitivity(double h = 1e-6);

  /// Number of statics solves so far (including failed ones).
  long statics_solves() const { return statics_solves_; }
  /// Numeric factorizations of the statics Hessian so far (Newton's, the sensitivity's, failed
  /// attempts included): with statics_solves, where an optimizer's time goes.
  long factorizations() const { return solver_ ? solver_->total_factorizations() : 0; }
  const StaticsSummary& last_summary() const { return last_summary_; }

  const RobotModel& robot() const { return *robot_; }
  std::shared_ptr<const RobotModel> robot_ptr() const { return robot_; }
  const TetMesh& mesh() const { return *mesh_; }
  std::shared_ptr<const TetMesh> mesh_ptr() const { return mesh_; }
  /// The first region's material (the only one of a mesh without regions).
  const Material& material() const { return materials_.front(); }
  /// One material per region of the mesh.
  const std::vector<Material>& materials() const { return materials_; }
  const Vec3& gravity() const { return gravity_; }
  const StaticsOptions& statics_options() const { return options_; }
  /// The mass of each DOF (3n, kg): the lumped nodal masses, three times each.
  VecX dof_masses();
  GripCoupling& grips() { return grips_; }
  const GripCoupling& grips() const { return grips_; }
  StaticsSolver& solver() { ensure_built(); return *solver_; }
  /// See StaticsSolver::set_interrupt; an interrupted solve is not retried by continuation.
  void set_interrupt(std::function<bool()> interrupt);
  StaticsProblem& problem() { ensure_built(); return *problem_; }
  const NeoHookeanEnergy& elastic() const { return *elastic_; }
  const GravityEnergy& gravity_energy() const { return *gravity_energy_; }

  /// A running controller drives the scene from its own thread; nothing else may use the scene
  /// meanwhile (the solver's factorization and state are not shared). claim() by an owner that
  /// is not the current one throws std::runtime_error; release() by the owner frees it.
  void claim(const void* owner, const char* who);
  void release(const void* owner) noexcept;
  bool claimed() const noexcept { return owner_.load() != nullptr; }
  /// Throws std::runtime_error naming `call` while a controller drives the scene: the guard of
  /// the scene's Python entry points.
  void check_not_claimed(const char* call) const;

 private:
  static constexpr int kMaxContinuationPieces = 16;
  // every exit from a probing call, normal or by exception, puts the scene back at (theta, x)
  struct RestoreOnExit {
    ShapeScene& scene;
    const VecX& theta;
    const VecX& x;
    ~RestoreOnExit() { scene.restore_state(theta, x); }
  };
  void ensure_built();
  StaticsSummary solve_from_state(const VecX& theta);
  /// Where Newton starts at theta: the first- or second-order prediction from the current state
  /// (StaticsOptions::prediction_order). @pre the exact factorization at the current state is held.
  VecX predicted_equilibrium(const VecX& theta);
  /// x + (dx/dtheta)(theta - theta_). @pre the exact factorization at the current state is held.
  VecX first_order_prediction(const VecX& theta) const;
  /// (dx/dtheta) dtheta by one back-substitution. @pre as first_order_prediction.
  VecX equilibrium_velocity(const VecX& dtheta) const;
  /// The same from the remembered dx/dtheta where that serves (one product), else as above.
  VecX remembered_velocity(const VecX& dtheta);
  /// Whether the expansion offered to the trial being solved (solve_trial) serves its start along dtheta.
  bool expansion_serves(const VecX& dtheta) const;
  /// Factorize the exact Hessian at the current state unless held. @throws std::runtime_error,
  /// naming `who`, where it is not positive definite.
  void require_factorization(const char* who);
  void restore_state(const VecX& theta, const VecX& x);
  // after a solve at theta: take its state if it converged, else go back to the scene's
  void keep_if_converged(const VecX& theta, const StaticsSummary& s);
  /// Put the parameters into the material, the energies and the grips; no solve. @pre validated.
  void apply_parameters(const SceneParameters& parameters);
  /// Newton from `start` at `theta` with the current parameters, for finite differences; the
  /// scene's state is not updated. @throws std::runtime_error naming `who` when it fails.
  VecX solve_perturbed(const VecX& theta, const VecX& start, const char* who);
  /// The scale of the flat parameter k for finite differences (see finite_difference_parameter_sensitivity).
  double parameter_scale(Index k) const;
  std::shared_ptr<const RobotModel> robot_;
  std::shared_ptr<const TetMesh> mesh_;
  std::vector<Material> materials_;
  Vec3 gravity_;
  VecX theta0_, theta_;
  StaticsOptions options_;
  GripCoupling grips_;
  std::shared_ptr<NeoHookeanEnergy> elastic_;
  std::shared_ptr<GravityEnergy> gravity_energy_;
  std::shared_ptr<StaticsProblem> problem_;
  std::unique_ptr<StaticsSolver> solver_;
  std::function<bool()> interrupt_;
  const PathExpansion* trial_expansion_ = nullptr;  // during solve_trial: offered to its start, if given
  VecX x_;
  // What is known at one state (theta, x) under one set of parameters, for path_derivatives and
  // predictions: the energy gradient the solve that reached it left (the force there) and dx/dtheta
  // once asked for. at_state() empties it when the scene is no longer at that state, or anything
  // else they depend on changed, also through the solver() and problem() accessors: the grip
  // springs' targets (an offset, a target moved by hand), a Hessian-affecting parameter, the
  // pattern, the fixed nodes. One state only: a rejected trial's return empties it.
  struct StateCache {
    VecX theta, x;
    MatX3 targets;
    VecXi fixed;
    std::uint64_t hessian_revision = 0;
    int pattern = -1;
    long parameters = -1;
    VecX gradient;
    MatX sensitivity;
    bool sensitivity_adopted = false;  // from an adopted factorization (StaticsSolver::adopt_factorization)
    // an exact dx/dtheta serves anyone; one from an adopted factorization only while that is held
    bool sensitivity_usable(bool adopted_held) const {
      return sensitivity.size() > 0 && (!sensitivity_adopted || adopted_held);
    }
  };
  StateCache& at_state();
  // after a solve that ended at the scene's state: the solver's last gradient is the force there
  void remember_solver_gradient();
  StateCache cache_;
  long parameters_revision_ = 0;  // apply_parameters counts
  bool solved_ = false;
  long statics_solves_ = 0;
  StaticsSummary last_summary_;
  std::atomic<const void*> owner_{nullptr};
  std::string owner_name_;
};

}  // namespace pliant
