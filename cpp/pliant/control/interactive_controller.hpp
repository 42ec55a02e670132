#pragma once
/// @file
/// Runs optimizer iterations continuously in a background thread while targets change, and
/// publishes a joint path a real robot can follow with the object's equilibrium along it.

#include <pliant/control/centerline_target.hpp>
#include <pliant/control/joint_path.hpp>
#include <pliant/control/node_targets.hpp>
#include <pliant/control/optimizer.hpp>
#include <pliant/control/scene_parameters.hpp>
#include <pliant/control/smoothness.hpp>

#include <atomic>
#include <condition_variable>
#include <functional>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

namespace pliant {

struct ControllerOptions {
  OptimizerOptions optimizer;  ///< method (BFGS, LBFGS or GAUSS_NEWTON) and its options
  /// Per-joint velocity and acceleration limits of the published path. Empty (the default):
  /// PathLimits::from_robot, i.e. 30 % of the hardware velocity limits reached in 0.5 s, the
  /// EGM streamer's defaults.
  PathLimits path_limits;
  /// Seconds per path cycle: the published joints move by one cycle of the limited profile per
  /// cycle; 4 ms is EGM's controller cycle, so the streamer's generator steps the same profile.
  double path_cycle = 0.004;
  /// The optimizer's point stays within lead_time seconds of full-speed motion of the published
  /// path, per joint: each optimizer step is bounded by what the robot can follow soon, and the
  /// optimizer's equilibrium stays on the branch the path is on.
  double lead_time = 0.25;
  /// Largest joint change (rad) of one continuation piece along the published path.
  double continuation_step = 0.02;
  /// Controller seconds per wall-clock second: 1 for a real robot; a scripted sequence run
  /// faster than real time passes its speed-up, so the path is limited in the script's time.
  double clock_rate = 1.0;
  /// The targets count as met (status CONVERGED) when the mean target error is at most this (m).
  double target_tolerance = 5e-4;
  /// Weight w (m^2 / rad^2) of w/2 |theta - theta_edit|^2, theta_edit the published joints when
  /// the targets last changed: joints the targets do not constrain (e.g. a wrist roll) stay where
  /// they are instead of drifting. Small enough to bias a met target by micrometres. 0 disables.
  double regularization = 1e-6;
  /// A continuation piece whose equilibrium lies further than this (m, at some node) from its
  /// first-order prediction is reported as a snap-through, as is a published equilibrium that
  /// differs by more than this from the optimizer's at the same joints.
  double snap_tolerance = 2e-3;
  /// Controller seconds between stability-margin evaluations of the published state (a
  /// shift-invert Lanczos run, ~20 back-substitutions); 0 evaluates every published state, a
  /// negative value never.
  double stability_period = 0.05;
  /// Path points remembered (one per continuation_step of motion, and every stop) for restore()
  /// to retrace when the straight way back would leave the object on another equilibrium.
  size_t path_memory = 20000;
  double idle_wait = 0.02;        ///< seconds to sleep when settled and nothing changed
  size_t history_limit = 100000;  ///< entries kept (oldest dropped)
  /// A step still running this long (s; or 4x the recent typical step, if longer) when the
  /// targets change is given up, and the optimizer restarts on the new targets: a user who
  /// moved on should not wait for a hard line search on targets that no longer exist. After two
  /// interrupted steps in a row the next runs to its end, so slow steps still progress in a drag.
  double interrupt_after = 0.25;
  /// The optimizer stops (status BEST_REACHABLE, unless the targets are met) when, over its
  /// last stall_window controller seconds of steps the path did not hold back, the objective
  /// fell by less than stall_fraction of itself and the mean target error by less than
  /// stall_error (m): along a barrier the optimizer can creep for a minute by micrometres (a
  /// target a metre up: 30 s for the last 0.3 mm of 58.7 mm). 0 for stall_window disables.
  double stall_window = 1.0;
  double stall_fraction = 2e-3;
  double stall_error = 5e-5;
};

/// What the controller is doing, in the words the GUI, sequences and the CLI share.
enum class ControlStatus {
  IDLE,            ///< no targets: holding the pose
  WORKING,         ///< the optimizer is improving, or the robot is still moving to its point
  CONVERGED,       ///< the targets are met within target_tolerance, and the robot is there
  BEST_REACHABLE,  ///< nothing left to improve, the robot is there, but the error exceeds the tolerance
  FAILED,          ///< the thread stopped on an error (see InteractiveController::last_error)
};
/// "idle", "working", "converged", "best reachable", "failed".
const char* to_string(ControlStatus s);

/// What keeps a BEST_REACHABLE state from meeting its targets.
enum class ActiveConstraint {
  NONE,         ///< not best-reachable
  REACH,        ///< no constraint is active: the shape is out of the robot's reach (or not a shape the object takes)
  JOINT_LIMIT,  ///< a joint sits at or near its limit
  COLLISION,    ///< two robot parts are at the collision barrier's margin
  STABILITY,    ///< the stability barrier keeps the object from getting closer to buckling
  /// the optimizer's answer lies on another equilibrium branch than the one the path moves the
  /// object along (it needs a snap-through that moving there does not give): the best on this one
  BRANCH,
};
/// "", "reach", "joint limit", "collision", "stability", "equilibrium branch".
const char* to_string(ActiveConstraint c);

/// The latest published state: the path point the robot is commanded to, with the object's
/// equilibrium reached along that path.
struct ControllerState {
  /// Published joint angles (rad): a sample of the path (within the joint and motion limits),
  /// the last at which the object's equilibrium was solved; it trails the path by at most one
  /// continuation piece while moving, and is the path's position at rest.
  VecX theta;
  VecX velocity;              ///< joint velocity of the path at that sample (rad/s)
  VecX goal;                  ///< where the path heads: the optimizer's point, or the next point of a way back (rad)
  VecX x;                     ///< flat 3n equilibrium at theta, by continuation along the path (m)
  double error = 0.0;         ///< mean target error at x (m), NaN without targets
  double objective = 0.0;     ///< objective at the optimizer's point
  double stability_margin = 0.0;  ///< softest-mode eigenvalue at x (1/s^2; see solvers/stability.hpp)
  long iterations = 0;        ///< optimizer iterations since start
  long statics_solves = 0;    ///< by the optimizer and along the path
  double time = 0.0;          ///< controller seconds since start() at which the path was at theta
  ControlStatus status = ControlStatus::IDLE;
  ActiveConstraint active_constraint = ActiveConstraint::NONE;
  /// Settled on the path's branch after arrivals on others gained nothing (the status text says
  /// "another equilibrium branch"; active_constraint is BRANCH unless a limit or collision is).
  bool branch_blocked = false;
  /// One line: the status word and, for best reachable, what is active (e.g.
  /// "best reachable (joint limit: yumi_joint_2_l)").
  std::string status_text = "idle";
  bool moving = false;        ///< the path is not at rest
  long target_version = 0;    ///< increases with every change of targets
  long interrupted_steps = 0; ///< steps given up because the targets changed (or stop())
  long snap_throughs = 0;     ///< branch jumps detected along the path (see snap_tolerance)
  double last_snap_time = -1.0;  ///< controller time of the last one (s), -1 before any
  double last_snap_size = 0.0;   ///< its size (m, largest node distance from the prediction)
  long path_failures = 0;     ///< follows that found no equilibrium along the path (it then holds where x was solved)
  long retraced_returns = 0;  ///< restores that took another way than the straight one (it would snap)
  /// Restores for which no simulated way back ended on the state returned to: the straight way
  /// was taken, and the object ends on another equilibrium (counted as a snap-through too).
  long unplanned_returns = 0;
  bool planning = false;      ///< a restore's way back is being planned (the path holds meanwhile)
  /// Model parameter updates applied (set_parameters); the published x is the equilibrium
  /// under the parameters of that many updates.
  long parameters_version = 0;
  /// Why the last parameter update was refused (no equilibrium at the published joints under
  /// them; the previous parameters were kept), empty when it was applied.
  std::string parameters_error;
};

/// Interactive shape control (the GUI's engine): owns a thread that runs optimizer steps on the
/// scene while the user changes node targets or a centre-line at any moment. Target changes are
/// staged under a mutex and applied between iterations; the published state is double-buffered.
///
/// The published joints are a path, not the optimizer's iterates: they move toward the
/// optimizer's point one path cycle at a time within per-joint velocity and acceleration limits
/// (the streamer's defaults), and the object's equilibrium is solved along that path by
/// continuation on a twin of the scene, so it is the branch the real object, moved along the same
/// path, is on. The scene must not be used by anyone else while the controller runs; at stop()
/// it is left at the published state.
class InteractiveController {
 public:
  /// @param[in] extra_terms further objective terms (barriers, user terms), shared, not copied:
  /// while the controller runs its thread evaluates them, so nobody else may (CollisionBarrier,
  /// for one, keeps a mutable workspace). The constructor does not read the scene's state, so a
  /// controller can be made while another still runs on the scene; start() snapshots the scene
  /// once that one has stopped. Before start() the published state has empty theta and x.
  /// @throws std::invalid_argument for invalid options (naming the field).
  InteractiveController(std::shared_ptr<ShapeScene> scene, std::vector<std::shared_ptr<ObjectiveTerm>> extra_terms,
                        std::shared_ptr<CenterlineTarget> centerline, const ControllerOptions& options);
  virtual ~InteractiveController();
  InteractiveController(const InteractiveController&) = delete;
  InteractiveController& operator=(const InteractiveController&) = delete;

  /// Start the thread from the scene's current state, at rest. No-op when running.
  void start();
  /// Stop and join the thread, leaving the scene at the published state. No-op when stopped.
  void stop();
  bool running() const { return running_.load(); }
  /// Fault injection, for tests of a path the object cannot follow: statics along the published
  /// path fails wherever fails_at(joints) is true, as when no equilibrium is found there (the
  /// object snaps or buckles). Takes effect at the next start().
  void set_path_fault(std::function<bool(const VecX&)> fails_at) { path_fault_ = std::move(fails_at); }

  /// Set, move or add the target of one node (m). @throws for a bad node or a non-finite target.
  void set_target(Index node, const Vec3& target);
  /// Replace all node targets.
  void set_targets(ConstRef<VecXi> nodes, ConstRef<MatX3> targets);
  /// Remove one node's target (false when it had none), or all of them.
  bool remove_target(Index node);
  void clear_targets();
  /// Set or clear (0 rows) the centre-line curve. @throws when the controller has no centre-line term.
  void set_centerline(ConstRef<MatX3> curve);
  /// Return to a state seen before (undo): replace the node targets and the centre-line (0 rows:
  /// none) and restart the optimizer from (theta, x), an equilibrium at theta. The published path
  /// comes to rest where braking stops it, then moves there within its limits: by the straight
  /// way if a simulation of it ends on x, else by the first of these that does: retracing the path
  /// the robot took since it was at theta (an elastic object moved back along its path returns to
  /// where it was, unless the path crossed a snap-through), or going by the reference
  /// configuration theta0. The simulation (the robot's own motion profile and the same
  /// continuation solves, on a twin of the scene) runs on a thread of its own while the path
  /// brakes and the controller stays responsive; the live path then makes exactly the simulated
  /// motion, so the object ends where the plan said. A real object near a bifurcation can still
  /// end elsewhere: its other equilibrium is then reported as a snap-through and the optimizer
  /// goes on from the real state. A new edit or restore during planning abandons the plan.
  /// `settled`: the state was one the controller had settled in (converged or best reachable);
  /// once there it settles again without optimizing, so the object is as the user saw it (an
  /// optimizer stopped by the stall rule would otherwise creep on from it). Otherwise the
  /// optimizer goes on from it on its targets. `branch_blocked`: that settled state was blocked
  /// on the path's branch (ControllerState::branch_blocked), which its status then says again.
  /// @throws std::invalid_argument for bad sizes, a theta outside the limits or an x not admissible.
  void restore(ConstRef<VecX> theta, ConstRef<VecX> x, ConstRef<VecXi> nodes, ConstRef<MatX3> targets,
               ConstRef<MatX3> centerline, bool settled = false, bool branch_blocked = false);

  /// Change the scene's model parameters (material, grip stiffness, grip offsets: e.g. fitted to
  /// observations of the real object while the controller runs, pliant.calibrate.ClosedLoop).
  /// Applied between iterations: the object is re-solved at the published joints under them
  /// (from its equilibrium there, so on the branch the real object is on), then the optimizer
  /// restarts from that state on the same targets. state().parameters_version counts the updates
  /// applied; one the object has no equilibrium under is refused (state().parameters_error) and
  /// the previous parameters kept. Undo states saved before an update are equilibria of the old
  /// model: a restore then lands where the new model puts the object at their joints.
  ///
  /// With observed_x (3n, m), the equilibrium the real object was seen in at observed_theta (e.g.
  /// the calibration's fitted state that reproduces the markers), the object is then re-solved at
  /// the published joints by Newton from observed_x: x(theta) can have several equilibria (a bar
  /// buckled up or down), and the real object may be on another branch than the model was; this
  /// puts the model on the real one. The robot does not move for it. If Newton does not converge
  /// from there (the joints moved far since, an inverted guess), the object stays where the
  /// parameters alone put it. @throws std::invalid_argument for invalid parameters, a wrong
  /// number of grip offsets, or an observed state of the wrong size or not finite.
  void set_parameters(const SceneParameters& parameters, const VecX& observed_theta = VecX(),
                      const VecX& observed_x = VecX());
  /// Updates staged so far (state().parameters_version reaches it once all are applied).
  long parameters_staged() const { return staged_parameters_version_.load(); }
  /// An independent scene at the published state (joints, the equilibrium there, the parameters
  /// in use), safe while the controller runs: its thread makes it between iterations (waiting for
  /// a running step to end, at most `timeout` s). For work beside the controller, e.g. fitting
  /// parameters to observations of the real object. Not running: a twin of the scene.
  /// @throws std::runtime_error when the thread does not answer within timeout or has failed.
  std::unique_ptr<ShapeScene> published_twin(double timeout = 30.0);

  /// The latest published state (a copy; safe from any thread).
  ControllerState state() const;
  /// (time, error, objective) of every published sample while not idle since start().
  std::vector<HistoryEntry> history() const;
  /// Block until the controller settled on the current targets (CONVERGED, BEST_REACHABLE or
  /// IDLE, the robot at rest) and return true; false on timeout, or at once when the thread is not
  /// running (not started, or it failed).
  bool wait_settled(double timeout) const;
  /// The version of the targets set so far (the published state's target_version reaches it once
  /// the thread has applied them).
  long target_version() const { return staged_version_.load(); }
  /// Settled on the current targets (CONVERGED, BEST_REACHABLE or IDLE for the latest version).
  bool settled() const;
  /// The last error the thread hit (empty when none); the thread stops on an error.
  std::string last_error() const;
  const PathLimits& path_limits() const { return options_.path_limits; }
  const ControllerOptions& options() const { return options_; }

 private:
  struct Restore {
    VecX theta, x;
    bool settled = false;  // a state the controller had settled in (restore)
    bool branch_blocked = false;  // and it was blocked on the path's branch there
  };
  void run();
  // after staging an edit (under staged_mutex_): mark it for the thread, and wake it
  void staged_edit();
  // thread side: staged targets into the objective; staged parameters handed out
  bool apply_pending(std::optional<Restore>& restore, std::optional<SceneParameters>& parameters,
                     std::optional<Restore>& observed);
  bool has_targets() const;
  void serve_twin_requests(const ShapeScene* published);  // thread side: answer published_twin()
  void classify(ControllerState& s, const VecX& theta, bool path_blocked, bool branch_blocked) const;
  std::shared_ptr<ShapeScene> scene_;
  std::unique_ptr<ShapeScene> path_scene_;
  std::function<bool(const VecX&)> path_fault_;
  ControllerOptions options_;
  Objective objective_;
  std::shared_ptr<NodeTargets> node_targets_;
  std::shared_ptr<CenterlineTarget> centerline_;
  std::shared_ptr<Smoothness> regularization_;
  std::vector<std::shared_ptr<ObjectiveTerm>> extra_terms_;

  mutable std::mutex staged_mutex_;
  std::map<Index, Vec3> staged_targets_;
  bool staged_centerline_set_ = false;
  MatX3 staged_centerline_;
  std::optional<Restore> staged_restore_;
  std::optional<SceneParameters> staged_parameters_;
  std::optional<Restore> staged_observed_;  // the object as observed, with the staged parameters
  // published_twin() requests, served by the thread between iterations
  std::vector<std::promise<std::unique_ptr<ShapeScene>>> twin_requests_;
  std::atomic<long> staged_parameters_version_{0};
  std::atomic<long> staged_version_{0};
  long applied_version_ = -1;

  mutable std::mutex state_mutex_;
  mutable std::condition_variable state_cv_;
  ControllerState state_;
  std::vector<HistoryEntry> history_;
  std::string error_;

  std::atomic<bool> running_{false};
  std::atomic<bool> stop_requested_{false};
  std::condition_variable wake_cv_;
  std::thread thread_;
};

}  // namespace pliant
