#pragma once
/// @file
/// Runs optimizer iterations continuously in a background thread while targets change.

#include <pliant/control/centerline_target.hpp>
#include <pliant/control/node_targets.hpp>
#include <pliant/control/optimizer.hpp>
#include <pliant/control/smoothness.hpp>

#include <atomic>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <thread>

namespace pliant {

struct ControllerOptions {
  OptimizerOptions optimizer;      ///< method (BFGS, LBFGS or GAUSS_NEWTON) and its options
  double smoothness_weight = 0.0;  ///< w of w/2 |theta - theta_published|^2, damping jumps while dragging
  double idle_wait = 0.02;         ///< seconds to sleep when converged and nothing changed
  size_t history_limit = 100000;   ///< entries kept (oldest dropped)
  /// A step still running this long (s; or 4x the recent typical step, if longer) when the
  /// targets change is given up, and the optimizer restarts on the new targets: a user who
  /// moved on should not wait for a hard line search on targets that no longer exist. After two
  /// interrupted steps in a row the next runs to its end, so slow steps still progress in a drag.
  double interrupt_after = 0.25;
};

/// The latest published state.
struct ControllerState {
  VecX theta;               ///< joint angles (rad), always within the joint limits
  VecX x;                   ///< flat 3n equilibrium at theta (m)
  double error = 0.0;       ///< mean target error (m), NaN without targets
  double objective = 0.0;
  long iterations = 0;      ///< optimizer iterations since start
  long statics_solves = 0;
  double time = 0.0;        ///< seconds since start()
  bool converged = false;   ///< the optimizer found nothing to improve for the current targets
  long target_version = 0;  ///< increases with every change of targets
  long interrupted_steps = 0;  ///< steps given up because the targets changed (or stop())
};

/// Interactive shape control (the GUI's engine): owns a thread that runs optimizer steps on the
/// scene while the user changes node targets or a centre-line at any moment. Target changes are
/// staged under a mutex and applied between iterations; the published state is double-buffered.
/// The scene must not be used by anyone else while the controller runs.
class InteractiveController {
 public:
  /// @param[in] extra_terms further objective terms (barriers, user terms), shared, not copied.
  InteractiveController(std::shared_ptr<ShapeScene> scene, std::vector<std::shared_ptr<ObjectiveTerm>> extra_terms,
                        std::shared_ptr<CenterlineTarget> centerline, const ControllerOptions& options);
  virtual ~InteractiveController();
  InteractiveController(const InteractiveController&) = delete;
  InteractiveController& operator=(const InteractiveController&) = delete;

  /// Start the thread (from the scene's current state). No-op when running.
  void start();
  /// Stop and join the thread. No-op when stopped.
  void stop();
  bool running() const { return running_.load(); }

  /// Set, move or add the target of one node (m). @throws for a bad node or a non-finite target.
  void set_target(Index node, const Vec3& target);
  /// Replace all node targets.
  void set_targets(ConstRef<VecXi> nodes, ConstRef<MatX3> targets);
  /// Remove one node's target (false when it had none), or all of them.
  bool remove_target(Index node);
  void clear_targets();
  /// Set or clear (0 rows) the centre-line curve. @throws when the controller has no centre-line term.
  void set_centerline(ConstRef<MatX3> curve);

  /// The latest published state (a copy; safe from any thread).
  ControllerState state() const;
  /// (time, error, objective) of every iteration since start().
  std::vector<HistoryEntry> history() const;
  /// Block until the optimizer converged on the current targets or timeout (s) passed.
  bool wait_converged(double timeout) const;
  /// The last error the thread hit (empty when none); the thread stops on an error.
  std::string last_error() const;

 private:
  void run();
  void apply_pending();  // thread side: copy staged targets into the objective
  std::shared_ptr<ShapeScene> scene_;
  ControllerOptions options_;
  Objective objective_;
  std::shared_ptr<NodeTargets> node_targets_;
  std::shared_ptr<CenterlineTarget> centerline_;
  std::shared_ptr<Smoothness> smoothness_;

  mutable std::mutex staged_mutex_;
  std::map<Index, Vec3> staged_targets_;
  bool staged_centerline_set_ = false;
  MatX3 staged_centerline_;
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
