#pragma once
/// @file
/// The published joint path and the object moved along it, one path cycle at a time. The same
/// code runs the live path and simulates a planned one, so a plan sees exactly the motion and
/// the statics solves the live path will make, however the controller thread is scheduled.

#include <pliant/control/joint_path.hpp>
#include <pliant/control/shape_scene.hpp>

#include <vector>

namespace pliant {

/// Steps a JointPath toward the current point of a route and solves a scene along it.
///
/// The route's points are headed for one after the other: the next once the path is within half
/// of route_spacing of the current one (it passes them without braking), or, for a route that
/// starts with a stop, once at rest on its first point. The object follows by continuation
/// (ShapeScene::follow) whenever the path has moved a piece (largest joint) since the last
/// solve, and when it comes to rest. The scene's state is therefore a sample of the path: the
/// joints the path had at sample_time(), with the object's equilibrium there.
///
/// A follow that fails (no equilibrium found along the way: the object would snap or buckle, or
/// statics could not tell) makes the runner hold: the path heads back to the joints where the
/// object was last solved, and no follow is tried until it rests there or is sent elsewhere.
/// Retrying every cycle would cost a failed continuation (tens of solves) per 4 ms cycle, and
/// would let the path, which the robot follows, run on where the object was never solved.
class PathRunner {
 public:
  /// @param[in] scene solved, at the path's position; driven by this runner from now on.
  PathRunner(const JointPath& path, ShapeScene& scene, double piece, double route_spacing);

  /// Head for one goal (clears the route, ends a hold).
  void head_for(const VecX& goal);
  /// Head for these points in turn; with stop_first the path comes to rest on the first before
  /// it heads for the second. Ends a hold. @pre route is not empty.
  void follow_route(std::vector<VecX> route, bool stop_first);
  /// The point the path heads for now.
  const VecX& goal() const { return route_[at_]; }
  const std::vector<VecX>& route() const { return route_; }
  /// At rest on the route's last point (and the object solved there).
  bool arrived() const { return path_.arrived(route_.back()); }
  /// Holding after a failed follow: heading back to the scene's joints, not solving meanwhile.
  bool holding() const { return holding_; }

  struct Cycles {
    int solves = 0;               ///< follow() calls made
    bool reached = true;          ///< every follow reached its joints
    double max_correction = 0.0;  ///< largest first-order correction of those (m), see PathStepSummary
  };
  /// Advance by `cycles` path cycles, or fewer: it returns after a follow that failed, so the
  /// caller learns of it at once. on_cycle(path) runs after each cycle.
  template <class OnCycle>
  Cycles advance(long cycles, OnCycle&& on_cycle) {
    Cycles out;
    for (long c = 0; c < cycles && out.reached; ++c) {
      step_cycle(out);
      on_cycle(path_);
    }
    return out;
  }
  Cycles advance(long cycles) {
    return advance(cycles, [](const JointPath&) {});
  }

  const JointPath& path() const { return path_; }
  /// Path cycles stepped so far.
  long cycles() const { return cycles_; }
  /// Seconds (of path time) at which the path was at the scene's joints; once at rest there, the
  /// current time.
  double sample_time() const { return sample_cycle_ * path_.cycle_time(); }
  /// The path's velocity at that sample (rad/s).
  const VecX& sample_velocity() const { return sample_velocity_; }

 private:
  void step_cycle(Cycles& out);
  JointPath path_;
  ShapeScene& scene_;
  double piece_, spacing_;
  std::vector<VecX> route_;
  size_t at_ = 0;
  bool stop_first_ = false;
  bool holding_ = false;
  long cycles_ = 0, sample_cycle_ = 0;
  VecX sample_velocity_;
};

}  // namespace pliant
