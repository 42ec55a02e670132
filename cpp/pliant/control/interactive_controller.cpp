#include "interactive_controller.hpp"

#include <pliant/common/errors.hpp>
#include <pliant/common/timer.hpp>
#include <pliant/control/collision_barrier.hpp>
#include <pliant/control/joint_limit_barrier.hpp>
#include <pliant/control/path_runner.hpp>
#include <pliant/control/stability_barrier.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <future>
#include <limits>
#include <sstream>

namespace pliant {

const char* to_string(ControlStatus s) {
  switch (s) {
    case ControlStatus::IDLE: return "idle";
    case ControlStatus::WORKING: return "working";
    case ControlStatus::CONVERGED: return "converged";
    case ControlStatus::BEST_REACHABLE: return "best reachable";
    case ControlStatus::FAILED: return "failed";
  }
  return "unknown";
}

const char* to_string(ActiveConstraint c) {
  switch (c) {
    case ActiveConstraint::NONE: return "";
    case ActiveConstraint::REACH: return "reach";
    case ActiveConstraint::JOINT_LIMIT: return "joint limit";
    case ActiveConstraint::COLLISION: return "collision";
    case ActiveConstraint::STABILITY: return "stability";
    case ActiveConstraint::BRANCH: return "equilibrium branch";
  }
  return "unknown";
}

namespace {

void require(bool ok, const char* what) {
  if (!ok) throw_invalid("InteractiveController: ", what);
}

// Spacing (rad, largest joint) of the points of a retraced route: close enough to follow the
// path taken, far enough apart that the robot passes them without braking for each.
constexpr double kRouteSpacing = 0.1;
// arrivals with the optimizer's equilibrium on another branch than the path's, the last bringing
// the object no closer (1 %) than the best before it, before the controller settles on the path's
// branch (see ActiveConstraint::BRANCH)
constexpr int kBranchRetries = 3;

}  // namespace

InteractiveController::InteractiveController(std::shared_ptr<ShapeScene> scene,
                                             std::vector<std::shared_ptr<ObjectiveTerm>> extra_terms,
                                             std::shared_ptr<CenterlineTarget> centerline, const ControllerOptions& options)
    : scene_(std::move(scene)), options_(options), centerline_(std::move(centerline)), extra_terms_(std::move(extra_terms)) {
  if (!scene_) throw_invalid("InteractiveController: scene is null");
  std::string why;
  if (!options.optimizer.is_valid(&why)) throw_invalid("InteractiveController: ", why);
  if (options.optimizer.method == OptimizerMethod::IPOPT)
    throw_invalid("InteractiveController: Ipopt cannot run step by step; use bfgs, lbfgs or gauss_newton");
  const RobotModel& robot = scene_->robot();
  if (options_.path_limits.max_velocity.size() == 0 && options_.path_limits.max_acceleration.size() == 0)
    options_.path_limits = PathLimits::from_robot(robot);
  options_.path_limits.validate(robot);
  require(options.path_cycle >= 1e-4 && options.path_cycle <= 1.0, "path_cycle must be in [0.0001, 1] s");
  require(options.lead_time > 0 && std::isfinite(options.lead_time), "lead_time must be a positive number of seconds");
  require(options.continuation_step > 0 && std::isfinite(options.continuation_step),
          "continuation_step must be a positive angle (rad)");
  require(options.clock_rate > 0 && std::isfinite(options.clock_rate), "clock_rate must be a positive number");
  require(options.target_tolerance >= 0 && std::isfinite(options.target_tolerance),
          "target_tolerance must be a length >= 0 (m)");
  require(options.regularization >= 0 && std::isfinite(options.regularization), "regularization must be >= 0");
  require(options.snap_tolerance > 0 && std::isfinite(options.snap_tolerance), "snap_tolerance must be a positive length (m)");
  require(std::isfinite(options.stability_period), "stability_period must be finite");
  require(options.idle_wait > 0 && std::isfinite(options.idle_wait), "idle_wait must be a positive number of seconds");
  require(options.interrupt_after >= 0 && std::isfinite(options.interrupt_after),
          "interrupt_after must be a finite number of seconds >= 0");
  require(options.stall_window >= 0 && std::isfinite(options.stall_window),
          "stall_window must be a finite number of seconds >= 0 (0 disables)");
  require(options.stall_fraction >= 0 && options.stall_fraction < 1, "stall_fraction must lie in [0, 1)");
  require(options.stall_error >= 0 && std::isfinite(options.stall_error), "stall_error must be a length >= 0 (m)");
  node_targets_ = std::make_shared<NodeTargets>(scene_->mesh().num_nodes(), VecXi(0), MatX3(0, 3), 1.0);
  objective_.add_term(node_targets_);
  if (centerline_) objective_.add_term(centerline_);
  for (auto& t : extra_terms_) objective_.add_term(t);
  // Nothing here reads the scene's state (theta, x): a previous controller may still be running
  // on the scene, and start() takes the snapshot once it has stopped. theta0 is immutable.
  if (options.regularization > 0) {
    regularization_ = std::make_shared<Smoothness>(scene_->theta0(), options.regularization);
    objective_.add_term(regularization_);
  }
  state_.error = std::numeric_limits<double>::quiet_NaN();
}

InteractiveController::~InteractiveController() { stop(); }

void InteractiveController::start() {
  if (running_.load()) return;
  if (thread_.joinable()) thread_.join();
  scene_->claim(this, "InteractiveController");
  stop_requested_ = false;
  running_ = true;
  // the state readers see until the thread's first sample: the scene as it is, at rest
  if (regularization_) regularization_->set_reference(scene_->theta());
  const double margin = scene_->solved() && options_.stability_period >= 0 ? scene_->stability_margin() : 0.0;
  {
    std::lock_guard<std::mutex> lock(state_mutex_);
    history_.clear();
    error_.clear();
    state_.theta = state_.goal = scene_->theta();
    state_.velocity = VecX::Zero(state_.theta.size());
    state_.x = scene_->positions();
    state_.stability_margin = margin;
    state_.time = 0.0;
    state_.moving = false;
    state_.status = ControlStatus::WORKING;
    state_.status_text = to_string(ControlStatus::WORKING);
  }
  thread_ = std::thread([this] { run(); });
}

void InteractiveController::stop() {
  {
    std::lock_guard<std::mutex> lock(staged_mutex_);
    stop_requested_ = true;
  }
  wake_cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  // the robot is where the path is: leave the scene there
  if (path_scene_ && path_scene_->solved()) {
    try {
      scene_->set_state(path_scene_->theta(), path_scene_->positions());
    } catch (const std::exception&) {  // cannot happen for a state the path converged to; never throw from here
    }
  }
  scene_->release(this);
  running_ = false;
}

void InteractiveController::set_target(Index node, const Vec3& target) {
  if (node < 0 || node >= scene_->mesh().num_nodes())
    throw_out_of_range("InteractiveController.set_target: node ", node, " outside [0, ", scene_->mesh().num_nodes(), ")");
  if (!target.allFinite()) throw_invalid("InteractiveController.set_target: the target of node ", node, " is not finite");
  std::lock_guard<std::mutex> lock(staged_mutex_);
  staged_targets_[node] = target;
  staged_edit();
}

void InteractiveController::set_targets(ConstRef<VecXi> nodes, ConstRef<MatX3> targets) {
  NodeTargets check(scene_->mesh().num_nodes(), nodes, targets, 1.0);  // validates
  std::lock_guard<std::mutex> lock(staged_mutex_);
  staged_targets_.clear();
  for (Index k = 0; k < nodes.size(); ++k) staged_targets_[nodes[k]] = targets.row(k).transpose();
  staged_edit();
}

bool InteractiveController::remove_target(Index node) {
  std::lock_guard<std::mutex> lock(staged_mutex_);
  const bool had = staged_targets_.erase(node) > 0;
  if (had) staged_edit();
  return had;
}

void InteractiveController::clear_targets() {
  std::lock_guard<std::mutex> lock(staged_mutex_);
  staged_targets_.clear();
  staged_edit();
}

void InteractiveController::set_centerline(ConstRef<MatX3> curve) {
  if (!centerline_) throw_invalid("InteractiveController.set_centerline: this controller has no centre-line term");
  std::lock_guard<std::mutex> lock(staged_mutex_);
  if (curve.rows() > 0) {
    CenterlineTarget probe = *centerline_;  // copied under the lock apply_pending writes under
    probe.set_curve(curve);                 // validates before anything is staged
  }
  staged_centerline_set_ = true;
  staged_centerline_ = curve;
  staged_edit();
}

void InteractiveController::restore(ConstRef<VecX> theta, ConstRef<VecX> x, ConstRef<VecXi> nodes,
                                    ConstRef<MatX3> targets, ConstRef<MatX3> centerline, bool settled,
                                    bool branch_blocked) {
  const RobotModel& robot = scene_->robot();
  PLIANT_CHECK_SIZE(theta.size(), robot.nq(), "InteractiveController.restore: size of theta");
  PLIANT_CHECK_SIZE(x.size(), 3 * scene_->mesh().num_nodes(), "InteractiveController.restore: size of x");
  if (!theta.allFinite() || !x.allFinite()) throw_invalid("InteractiveController.restore: theta and x must be finite");
  const VecX lo = robot.lower_limits(), hi = robot.upper_limits();
  for (Index k = 0; k < theta.size(); ++k)
    if (theta[k] < lo[k] || theta[k] > hi[k])
      throw_invalid("InteractiveController.restore: theta[", k, "] is outside the limits of joint '",
                    robot.coordinate_names()[static_cast<size_t>(k)], "'");
  NodeTargets check(scene_->mesh().num_nodes(), nodes, targets, 1.0);
  if (centerline.rows() > 0 && !centerline_)
    throw_invalid("InteractiveController.restore: this controller has no centre-line term");
  std::lock_guard<std::mutex> lock(staged_mutex_);
  if (centerline.rows() > 0) {
    CenterlineTarget probe = *centerline_;
    probe.set_curve(centerline);
  }
  staged_targets_.clear();
  for (Index k = 0; k < nodes.size(); ++k) staged_targets_[nodes[k]] = targets.row(k).transpose();
  if (centerline_) {
    staged_centerline_set_ = true;
    staged_centerline_ = centerline;
  }
  staged_restore_ = Restore{theta, x, settled, settled && branch_blocked};
  ++staged_version_;
  wake_cv_.notify_all();
}

void InteractiveController::set_parameters(const SceneParameters& parameters, const VecX& observed_theta,
                                           const VecX& observed_x) {
  scene_->check_parameters(parameters, "InteractiveController.set_parameters");
  const bool observed = observed_theta.size() > 0 || observed_x.size() > 0;
  if (observed) {
    PLIANT_CHECK_SIZE(observed_theta.size(), scene_->robot().nq(), "InteractiveController.set_parameters: size of observed_theta");
    PLIANT_CHECK_SIZE(observed_x.size(), 3 * scene_->mesh().num_nodes(), "InteractiveController.set_parameters: size of observed_x");
    if (!observed_theta.allFinite() || !observed_x.allFinite())
      throw_invalid("InteractiveController.set_parameters: the observed state is not finite");
  }
  std::lock_guard<std::mutex> lock(staged_mutex_);
  staged_parameters_ = parameters;
  staged_observed_.reset();
  if (observed) staged_observed_ = Restore{observed_theta, observed_x};
  ++staged_parameters_version_;
  staged_edit();  // a change like an edit: a long step gives way to it, and it wakes the thread
}

void InteractiveController::staged_edit() {
  // a restore staged before it and not yet applied is no longer of a state the controller had
  // settled in for what is now asked: the optimizer confirms it
  if (staged_restore_) staged_restore_->settled = false;
  ++staged_version_;
  wake_cv_.notify_all();
}

std::unique_ptr<ShapeScene> InteractiveController::published_twin(double timeout) {
  std::future<std::unique_ptr<ShapeScene>> answer;
  {
    std::lock_guard<std::mutex> lock(staged_mutex_);
    // not running: the path's scene is the published state until stop() copies it into the scene
    if (!running_.load()) return (path_scene_ && path_scene_->solved() ? *path_scene_ : *scene_).twin();
    twin_requests_.emplace_back();
    answer = twin_requests_.back().get_future();
  }
  wake_cv_.notify_all();
  if (answer.wait_for(std::chrono::duration<double>(timeout)) != std::future_status::ready)
    throw std::runtime_error("InteractiveController.published_twin: the controller did not answer within " +
                             std::to_string(timeout) + " s");
  return answer.get();  // rethrows what the thread set (it stopped, or failed)
}

void InteractiveController::serve_twin_requests(const ShapeScene* published) {
  std::vector<std::promise<std::unique_ptr<ShapeScene>>> requests;
  {
    std::lock_guard<std::mutex> lock(staged_mutex_);
    requests.swap(twin_requests_);
  }
  for (auto& r : requests) {
    if (published != nullptr)
      r.set_value(published->twin());
    else
      r.set_exception(std::make_exception_ptr(std::runtime_error("InteractiveController.published_twin: the controller stopped")));
  }
}

bool InteractiveController::apply_pending(std::optional<Restore>& restore, std::optional<SceneParameters>& parameters,
                                          std::optional<Restore>& observed) {
  std::lock_guard<std::mutex> lock(staged_mutex_);
  if (staged_version_ == applied_version_) return false;
  parameters = std::move(staged_parameters_);
  staged_parameters_.reset();
  observed = std::move(staged_observed_);
  staged_observed_.reset();
  VecXi nodes(static_cast<Index>(staged_targets_.size()));
  MatX3 targets(static_cast<Index>(staged_targets_.size()), 3);
  Index k = 0;
  for (const auto& [node, t] : staged_targets_) {
    nodes[k] = node;
    targets.row(k++) = t.transpose();
  }
  node_targets_->set(nodes, targets);
  if (centerline_ && staged_centerline_set_) {
    if (staged_centerline_.rows() == 0)
      centerline_->clear();
    else
      centerline_->set_curve(staged_centerline_);
    staged_centerline_set_ = false;
  }
  restore = std::move(staged_restore_);
  staged_restore_.reset();
  applied_version_ = staged_version_;
  return true;
}

bool InteractiveController::has_targets() const {
  return node_targets_->num_residuals() > 0 || (centerline_ && centerline_->has_curve());
}

void InteractiveController::classify(ControllerState& s, const VecX& theta, bool path_blocked,
                                     bool branch_blocked) const {
  if (s.error <= options_.target_tolerance) {
    s.status = ControlStatus::CONVERGED;
    s.active_constraint = ActiveConstraint::NONE;
    s.status_text = to_string(s.status);
    return;
  }
  s.status = ControlStatus::BEST_REACHABLE;
  std::vector<std::string> limits, collisions;
  bool unstable = path_blocked;  // no equilibrium found further along the path
  const RobotModel& robot = scene_->robot();
  const auto names = robot.coordinate_names();
  for (const auto& term : extra_terms_) {
    if (const auto* jl = dynamic_cast<const JointLimitBarrier*>(term.get())) {
      const VecX m = jl->margins(theta);
      for (Index k = 0; k < m.size(); ++k)
        if (m[k] < jl->barrier().activation) limits.push_back(names[static_cast<size_t>(k)]);
    } else if (const auto* sb = dynamic_cast<const StabilityBarrier*>(term.get())) {
      unstable = unstable || s.stability_margin < sb->barrier().activation;  // the published margin
    } else if (const auto* cb = dynamic_cast<const CollisionBarrier*>(term.get())) {
      const VecX d = cb->distances(theta);
      const auto& pairs = cb->collision().pairs();
      const auto& spheres = cb->collision().spheres();
      const auto& links = robot.links();
      for (Index p = 0; p < d.size(); ++p) {
        if (d[p] >= cb->barrier().activation) continue;
        const auto& a = links[static_cast<size_t>(spheres[static_cast<size_t>(pairs[static_cast<size_t>(p)].first)].link)].name;
        const auto& b = links[static_cast<size_t>(spheres[static_cast<size_t>(pairs[static_cast<size_t>(p)].second)].link)].name;
        const std::string pair = a + " / " + b;
        if (std::find(collisions.begin(), collisions.end(), pair) == collisions.end()) collisions.push_back(pair);
      }
    }
  }
  // a joint pinned at a hard limit counts even without a barrier term
  const VecX lo = robot.lower_limits(), hi = robot.upper_limits();
  for (Index k = 0; k < theta.size(); ++k)
    if ((theta[k] <= lo[k] || theta[k] >= hi[k]) &&
        std::find(limits.begin(), limits.end(), names[static_cast<size_t>(k)]) == limits.end())
      limits.push_back(names[static_cast<size_t>(k)]);
  std::ostringstream text;
  text << to_string(s.status) << " (";
  auto list = [&](const char* what, const std::vector<std::string>& items, bool& first) {
    if (items.empty()) return;
    if (!first) text << "; ";
    text << what << ": ";
    for (size_t i = 0; i < items.size() && i < 3; ++i) text << (i ? ", " : "") << items[i];
    if (items.size() > 3) text << " and " << items.size() - 3 << " more";
    first = false;
  };
  bool first = true;
  list("joint limit", limits, first);
  list("collision", collisions, first);
  if (unstable) {
    text << (first ? "" : "; ") << "stability";
    first = false;
  }
  if (branch_blocked) {
    text << (first ? "" : "; ") << "another equilibrium branch";
    first = false;
  }
  if (first) text << "reach";
  text << ")";
  s.active_constraint = !limits.empty()       ? ActiveConstraint::JOINT_LIMIT
                        : !collisions.empty() ? ActiveConstraint::COLLISION
                        : unstable            ? ActiveConstraint::STABILITY
                        : branch_blocked      ? ActiveConstraint::BRANCH
                                              : ActiveConstraint::REACH;
  s.status_text = text.str();
}

namespace {

// The way back to a restored state, and whether it is another than the straight one.
struct ReturnPlan {
  std::vector<VecX> route;  // after the stop at `hold`
  bool retraced = false;    // another way than the straight one
  bool lands = false;       // its simulation ends on the state returned to
};

// What planning a way back needs, copied when the restore is applied: the planner runs on a
// thread of its own while the live path goes on.
struct ReturnRequest {
  std::unique_ptr<ShapeScene> scene;  // twin of the path's scene at that moment
  JointPath path;                     // the path's state then
  VecX hold;                          // where the path comes to rest before turning back
  std::vector<VecX> crumbs;           // points of the path taken so far
  VecX theta, x;                      // the state to return to
  VecX theta0;
  double piece, snap_tolerance;
};

// The way back: the first route whose simulation (a PathRunner on a twin, the live path's own
// motion and solves, from the same state) ends on x: straight; retracing the remembered path
// since it was at theta (elastic objects return along their path, unless it crossed a
// snap-through); going by theta0 (where the object rests as it was gripped). None does: the
// straight way, and the arrival check reports where the object ends. Gives up when cancelled.
ReturnPlan plan_return(const ReturnRequest& q, const std::atomic<bool>& cancel) {
  const long max_cycles = static_cast<long>(600.0 / q.path.cycle_time());
  auto lands_on = [&](const std::vector<VecX>& route, const std::atomic<bool>& dropped) {
    auto scratch = q.scene->twin();
    PathRunner runner(q.path, *scratch, q.piece, kRouteSpacing);
    std::vector<VecX> stops{q.hold};
    stops.insert(stops.end(), route.begin(), route.end());
    runner.follow_route(std::move(stops), true);
    for (long c = 0; c < max_cycles && !runner.arrived(); ++c) {
      if (cancel.load(std::memory_order_relaxed) || dropped.load(std::memory_order_relaxed)) return false;
      if (!runner.advance(1).reached) return false;
    }
    return runner.arrived() && max_node_distance(scratch->positions(), q.x) <= q.snap_tolerance;
  };
  // retracing the path the robot took since it was at theta, through every kRouteSpacing of it
  // (the path passes each within half of that), from its latest point at (or nearest to) theta
  std::vector<VecX> back;
  long best = -1;
  double best_d = 2.0 * q.piece;
  for (long k = static_cast<long>(q.crumbs.size()) - 1; k >= 0; --k) {
    const double d = (q.crumbs[static_cast<size_t>(k)] - q.theta).cwiseAbs().maxCoeff();
    if (d < best_d) {
      best_d = d;
      best = k;
      if (d == 0.0) break;
    }
  }
  for (long k = static_cast<long>(q.crumbs.size()) - 1; best >= 0 && k >= best; --k) {
    const VecX& c = q.crumbs[static_cast<size_t>(k)];
    if (back.empty() || (c - back.back()).cwiseAbs().maxCoeff() >= kRouteSpacing) back.push_back(c);
  }
  if (!back.empty()) back.push_back(q.theta);
  // the straight way and the retrace are simulated side by side (the controller thread mostly
  // waits meanwhile): the straight one is preferred, the retrace dropped once it lands
  std::atomic<bool> straight_lands{false};
  std::future<bool> retrace;
  if (!back.empty()) retrace = std::async(std::launch::async, [&] { return lands_on(back, straight_lands); });
  const std::atomic<bool> keep{false};
  ReturnPlan plan;
  plan.route = {q.theta};
  plan.lands = lands_on(plan.route, keep);
  straight_lands = plan.lands;
  const bool retrace_lands = retrace.valid() && retrace.get();
  if (plan.lands) return plan;
  if (retrace_lands) {
    plan.route = std::move(back);
  } else {
    // going by theta0, where the object rests as it was gripped
    plan.route = {q.theta0, q.theta};
    if (!lands_on(plan.route, keep)) {
      plan.route = {q.theta};  // nothing lands: the short way, and the arrival check reports it
      return plan;
    }
  }
  plan.retraced = plan.lands = true;
  return plan;
}

// The optimizer's progress over its last stall_window seconds of steps the path did not hold back.
class StallWatch {
 public:
  void clear() { samples_.clear(); }
  // Record a step at controller time t; true when a whole window lies behind it and neither the
  // objective nor the target error moved enough over it.
  bool add(double t, double objective, double error, const ControllerOptions& o) {
    samples_.push_back({t, objective, error});
    if (!(o.stall_window > 0)) return false;
    while (samples_.size() > 2 && t - samples_[1].t >= o.stall_window) samples_.pop_front();
    const Sample& a = samples_.front();
    if (t - a.t < o.stall_window) return false;
    const bool flat_objective = a.objective - objective <= o.stall_fraction * std::abs(a.objective);
    const bool flat_error = !(std::isfinite(a.error) && std::isfinite(error)) || a.error - error <= o.stall_error;
    return flat_objective && flat_error;
  }

 private:
  struct Sample {
    double t, objective, error;
  };
  std::deque<Sample> samples_;
};

// Where braking at full deceleration brings the path to rest.
VecX braking_point(const JointPath& path) {
  JointPath p = path;
  for (long c = 0; c < 100000 && !p.at_rest(); ++c) p.brake(1);
  return p.position();
}

}  // namespace

ControllerState InteractiveController::state() const {
  std::lock_guard<std::mutex> lock(state_mutex_);
  return state_;
}

std::vector<HistoryEntry> InteractiveController::history() const {
  std::lock_guard<std::mutex> lock(state_mutex_);
  return history_;
}

std::string InteractiveController::last_error() const {
  std::lock_guard<std::mutex> lock(state_mutex_);
  return error_;
}

namespace {
bool at_rest(const ControllerState& s, long version) {
  return (s.status == ControlStatus::CONVERGED || s.status == ControlStatus::BEST_REACHABLE ||
          s.status == ControlStatus::IDLE) &&
         s.target_version == version;
}
}  // namespace

bool InteractiveController::settled() const {
  std::lock_guard<std::mutex> lock(state_mutex_);
  return running_.load() && at_rest(state_, staged_version_.load());
}

bool InteractiveController::wait_settled(double timeout) const {
  std::unique_lock<std::mutex> lock(state_mutex_);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout);
  bool settled = false;
  state_cv_.wait_until(lock, deadline, [&] {
    if (!running_.load()) return true;
    settled = at_rest(state_, staged_version_.load());
    return settled;
  });
  return settled && running_.load();
}

void InteractiveController::run() {
  Timer clock;
  const long solves0 = scene_->statics_solves();
  // Long solves give up when stop() is called, or when the targets changed and the step has run
  // past its budget; the step is then discarded and the optimizer restarts on the new targets.
  // After two interrupted steps in a row the next one runs to its end, so that steps slower than
  // the budget still make progress during a long drag.
  double step_started = 0.0, typical_step = 0.0;
  bool fired = false;
  int interrupted_in_a_row = 0;
  struct InterruptGuard {
    ShapeScene& scene;
    ~InterruptGuard() { scene.set_interrupt(nullptr); }
  } guard{*scene_};
  scene_->set_interrupt([&] {
    if (stop_requested_.load()) return fired = true;
    if (staged_version_.load() == applied_version_ || interrupted_in_a_row >= 2) return false;
    const double budget = std::max(options_.interrupt_after, 4.0 * typical_step);
    if (clock.seconds() - step_started > budget) fired = true;
    return fired;
  });
  // a restore's way back is planned on a thread of its own; every exit from here abandons it
  std::future<ReturnPlan> planning;
  std::atomic<bool> cancel_plan{false};
  auto abandon_plan = [&] {
    if (!planning.valid()) return;
    cancel_plan = true;
    planning.wait();
    planning = {};
  };
  struct PlanGuard {
    std::function<void()> abandon;
    ~PlanGuard() { abandon(); }
  } plan_guard{abandon_plan};
  try {
    if (!scene_->solved()) {
      const StaticsSummary s = scene_->solve(scene_->theta());
      if (!s.converged()) throw std::runtime_error("statics failed at the start configuration: " + s.brief_report());
    }
    // the published path lives on a twin: the optimizer's trials never disturb it
    path_scene_ = scene_->twin();
    const long path_solves0 = path_scene_->statics_solves();
    const RobotModel& robot = scene_->robot();
    JointPath start_path(options_.path_limits, robot.lower_limits(), robot.upper_limits(), options_.path_cycle);
    start_path.reset(scene_->theta());
    PathRunner runner(start_path, *path_scene_, options_.continuation_step, kRouteSpacing);
    const JointPath& path = runner.path();
    if (path_fault_) path_scene_->set_interrupt([this, &path] { return path_fault_(path.position()); });
    const double dt = options_.path_cycle;
    const VecX lead = options_.path_limits.max_velocity * options_.lead_time;
    double next_margin = 0.0, margin = 0.0;
    bool margin_due = true;
    auto path_time = [&] { return static_cast<double>(runner.cycles()) * dt; };

    // adopted factorizations certify the optimizer's trials (ReducedProblem); what is published
    // is solved on path_scene_, whose solver never accepts them: every piece checked exactly
    ReducedProblem problem(*scene_, objective_);
    auto opt = make_theta_optimizer(options_.optimizer);
    bool started = false;
    bool done = false;       // the optimizer found nothing more to improve for these targets
    bool parked = false;     // restoring a state: the optimizer waits for the path to get there
    bool restored_settled = false;  // and that state was one the controller had settled in
    bool restored_branch = false;   // blocked on the path's branch there
    bool checked = false;    // the branch check of the current arrival was made
    long iterations = 0, interrupted = 0, snaps = 0, path_failures = 0, retraced = 0, unplanned = 0;
    long parameter_updates = 0;
    std::string parameters_error;
    bool resync = false;  // the scenes' state changed under the optimizer (new parameters)
    double last_snap_time = -1.0, last_snap_size = 0.0;
    // points of the published path, to retrace on a restore
    std::vector<VecX> crumbs{path.position()};
    auto remember = [&](const JointPath& p) {
      const VecX& q = p.position();
      if ((q - crumbs.back()).cwiseAbs().maxCoeff() < options_.continuation_step && !p.at_rest()) return;
      if (q == crumbs.back()) return;
      crumbs.push_back(q);
      if (crumbs.size() > options_.path_memory) crumbs.erase(crumbs.begin(), crumbs.begin() + crumbs.size() / 4);
    };
    VecX hold;  // while planning a restore: where the path rests before turning back
    StallWatch stall;
    // follows that found no equilibrium along the path since the targets last changed; at the
    // second the optimizer stops where the object was last solved (the first may come from the
    // optimizer's own iterates being on another branch: it goes on from the path's state)
    int failed_follows = 0;
    bool path_failed = false, path_blocked = false;
    // arrivals since the targets last changed where the optimizer's equilibrium was on another
    // branch than the path's (it restarts from the path's each time), and the best error the
    // path had at them: when the optimizer keeps finding its answer on the other branch and the
    // object comes no closer, it stops on the path's branch
    int branch_snaps = 0;
    double branch_best = std::numeric_limits<double>::infinity();
    bool branch_blocked = false;

    auto bound_to_path = [&] { problem.set_bounds(path.position() - lead, path.position() + lead); };
    auto at_box = [&](const VecX& th) {  // pressed against the lead box (not against a joint limit)
      for (Index j = 0; j < th.size(); ++j)
        if ((th[j] <= problem.lower()[j] && problem.lower()[j] > problem.joint_lower()[j]) ||
            (th[j] >= problem.upper()[j] && problem.upper()[j] < problem.joint_upper()[j]))
          return true;
      return false;
    };
    auto note_snap = [&](double size) {
      ++snaps;
      last_snap_time = path_time();
      last_snap_size = size;
    };
    // move the published path by the cycles the clock allows, and the object along it. The
    // path heads for the goal last published: that is the goal the robot (the streamer) has been
    // following meanwhile, even when this thread was busy (a long step).
    auto advance_path = [&] {
      const long cycles = static_cast<long>(std::floor((clock.seconds() * options_.clock_rate - path_time()) / dt));
      if (cycles <= 0) return;
      const PathRunner::Cycles st = runner.advance(cycles, remember);
      if (st.solves == 0) return;
      if (!st.reached) {
        ++path_failures;
        path_failed = true;
      }
      if (st.max_correction > options_.snap_tolerance) note_snap(st.max_correction);
      margin_due = true;
      checked = false;
    };
    // restart the optimizer from the published state (it is an equilibrium of the same scene)
    auto sync_to_path = [&] {
      scene_->set_state(path_scene_->theta(), path_scene_->positions());
      problem.reset_bounds();
      if (!opt->start(problem, path_scene_->theta())) throw std::runtime_error("statics failed at the published state");
    };

    while (!stop_requested_.load()) {
      serve_twin_requests(path_scene_.get());
      std::optional<Restore> restore;
      std::optional<SceneParameters> parameters;
      std::optional<Restore> observed;
      const bool changed = apply_pending(restore, parameters, observed);
      if (parameters) {
        // the object re-solved where the robot is, from the equilibrium it is on there; the
        // optimizer then goes on from that state (below: it is outside the optimizer's iterates)
        const SceneParameters before = path_scene_->parameters();
        const StaticsSummary s = path_scene_->set_parameters(*parameters);
        std::string refused;
        if (s.converged() && observed) {
          // and onto the branch the real object was seen on: from its observed equilibrium, moved
          // along the straight joint path to the published joints if the robot moved since (on a
          // scratch twin); a failure keeps the state above
          try {
            if (observed->theta == path_scene_->theta()) {
              path_scene_->solve_from_guess(path_scene_->theta(), observed->x);
            } else {
              auto scratch = path_scene_->twin();
              if (scratch->solve_from_guess(observed->theta, observed->x).converged() &&
                  scratch->follow(path_scene_->theta(), options_.continuation_step).reached)
                path_scene_->solve_from_guess(path_scene_->theta(), scratch->positions());
            }
          } catch (const std::invalid_argument&) {  // an inverted guess: not an equilibrium to take
          }
        }
        if (s.converged()) {
          scene_->set_state(path_scene_->theta(), path_scene_->positions());
          const StaticsSummary t = scene_->set_parameters(*parameters);  // already balanced: no Newton step
          if (!t.converged()) {
            path_scene_->set_parameters(before);
            refused = "the optimizer's scene found no equilibrium under them: " + t.brief_report();
          }
        } else {
          refused = "no equilibrium at the published joints under them: " + s.brief_report();
        }
        if (refused.empty()) {
          ++parameter_updates;
          margin_due = true;
          resync = started;  // the optimizer restarts from the published state
        }
        parameters_error = refused;
      }
      fired = false;
      step_started = clock.seconds();
      if (changed) abandon_plan();  // whatever is planned is for targets that are gone
      if (changed || !started) {
        // the edit starts from where the robot is (or from the state being restored)
        if (regularization_) regularization_->set_reference(restore ? restore->theta : path.position());
        if (restore) {
          // the path comes to rest, the way back is planned from there meanwhile
          hold = braking_point(path);
          runner.head_for(hold);
          cancel_plan = false;
          auto request = std::make_shared<ReturnRequest>(
              ReturnRequest{path_scene_->twin(), path, hold, crumbs, restore->theta, restore->x, scene_->theta0(),
                            options_.continuation_step, options_.snap_tolerance});
          planning = std::async(std::launch::async, [request, &cancel_plan] { return plan_return(*request, cancel_plan); });
          scene_->set_state(restore->theta, restore->x);
          problem.reset_bounds();
          started = opt->start(problem, restore->theta);
          parked = true;
          restored_settled = restore->settled;
          restored_branch = restore->branch_blocked;
        } else {
          parked = false;
          bound_to_path();
          const VecX& here = opt->theta();
          const bool inside = started && here == problem.clamp(here);
          if (resync || (started && !inside)) {
            sync_to_path();  // e.g. an edit while a restore was on its way: go on from the robot
          } else {
            started = started ? opt->refresh(problem) : opt->start(problem, scene_->theta());
          }
        }
        resync = false;
        if (!started && fired) continue;  // try again with what is staged now (or stop)
        if (!started) throw std::runtime_error("statics failed at the controller's configuration");
        opt->reset_memory();
        stall.clear();
        done = false;
        checked = false;
        failed_follows = 0;
        path_blocked = false;
        branch_snaps = 0;
        branch_best = std::numeric_limits<double>::infinity();
        branch_blocked = false;
      }
      if (planning.valid() && planning.wait_for(std::chrono::seconds(0)) == std::future_status::ready) {
        ReturnPlan plan = planning.get();
        if (plan.retraced) ++retraced;
        if (!plan.lands) ++unplanned;
        std::vector<VecX> stops{hold};
        stops.insert(stops.end(), plan.route.begin(), plan.route.end());
        runner.follow_route(std::move(stops), true);  // the motion the plan simulated
      }
      bool wait_for_path = false;
      if (!done && !parked) {
        bound_to_path();
        const OptimizerStatus s = opt->step(problem);
        const double took = clock.seconds() - step_started;
        typical_step = typical_step == 0.0 ? took : 0.8 * typical_step + 0.2 * took;  // cut steps count too
        if (fired) {  // its trials were cut short: nothing learnt; the new targets come first
          ++interrupted;
          ++interrupted_in_a_row;
          std::lock_guard<std::mutex> lock(state_mutex_);
          state_.interrupted_steps = interrupted;
          continue;
        }
        interrupted_in_a_row = 0;
        ++iterations;
        if (at_box(opt->theta())) {
          // the optimizer wants to go further than the robot can follow yet: let the path move
          wait_for_path = true;
          stall.clear();  // held back by the path: its slow progress says nothing
          if (s != OptimizerStatus::MAX_ITERATIONS) opt->reset_memory();
        } else if (s != OptimizerStatus::MAX_ITERATIONS) {
          done = true;  // converged, or nothing more to gain now
        } else if (stall.add(clock.seconds() * options_.clock_rate, opt->value(),
                             objective_.mean_target_error(scene_->positions()), options_)) {
          done = true;  // creeping (along a barrier): nothing worth the wait
        }
      }
      advance_path();
      if (path_failed) {
        // the path holds where the object was last solved (PathRunner); the optimizer goes on
        // from there, or, at the second failure for these targets, stops there
        path_failed = false;
        if (parked) {  // the way back did not go as simulated: no plan to trust any more
          abandon_plan();
          parked = false;
          ++unplanned;
        }
        sync_to_path();
        opt->reset_memory();
        stall.clear();
        path_blocked = ++failed_follows >= 2;
        done = path_blocked;
        checked = false;
      }
      const bool arrived = parked ? !planning.valid() && runner.arrived() : path.arrived(opt->theta());
      if (arrived && !checked && (done || parked)) {
        checked = true;
        // the optimizer's equilibrium at these joints came from its own iterates, the published
        // one from the path: the real object is on the path's
        const double gap = max_node_distance(path_scene_->positions(), scene_->positions());
        const bool snapped = gap > options_.snap_tolerance;
        if (snapped) {
          note_snap(gap);
          sync_to_path();
          const double error = objective_.mean_target_error(path_scene_->positions());
          branch_blocked = ++branch_snaps >= kBranchRetries && !(error < 0.99 * branch_best);
          branch_best = std::min(branch_best, error);
          done = branch_blocked;
          stall.clear();
        }
        if (parked) {
          parked = false;
          // a state the controller had settled in is shown as it was; any other, or one the
          // object did not come back to, the optimizer confirms (or improves)
          done = restored_settled && !snapped;
          branch_blocked = done && restored_branch;  // as it was, what blocked it included
          stall.clear();
        }
      }
      if (options_.stability_period >= 0 && margin_due && path_time() >= next_margin) {
        margin = path_scene_->stability_margin();
        next_margin = path_time() + options_.stability_period;
        margin_due = false;
      }

      // publish
      ControllerState s;
      // a sample of the path: joints where the object was solved, at the time the path was there
      s.theta = path_scene_->theta();
      s.velocity = runner.sample_velocity();
      // parked: the way back's points, in turn; holding: back to the last solved joints
      if (!parked && !runner.holding()) runner.head_for(opt->theta());
      s.goal = runner.goal();
      s.x = path_scene_->positions();
      s.error = objective_.mean_target_error(s.x);
      s.objective = opt->value();
      s.stability_margin = margin;
      s.iterations = iterations;
      s.statics_solves = (scene_->statics_solves() - solves0) + (path_scene_->statics_solves() - path_solves0);
      s.time = runner.sample_time();
      s.moving = !path.at_rest();
      s.target_version = applied_version_;
      s.interrupted_steps = interrupted;
      s.snap_throughs = snaps;
      s.last_snap_time = last_snap_time;
      s.last_snap_size = last_snap_size;
      s.path_failures = path_failures;
      s.retraced_returns = retraced;
      s.unplanned_returns = unplanned;
      s.planning = planning.valid();
      s.parameters_version = parameter_updates;
      s.parameters_error = parameters_error;
      const bool settled = done && !parked && arrived && checked;
      if (!settled) {
        s.status = ControlStatus::WORKING;
        s.status_text = to_string(s.status);
      } else if (!has_targets()) {
        s.status = ControlStatus::IDLE;
        s.status_text = to_string(s.status);
      } else {
        classify(s, s.theta, path_blocked, branch_blocked);
        s.branch_blocked = branch_blocked;
      }
      {
        std::lock_guard<std::mutex> lock(state_mutex_);
        const bool record = s.status != ControlStatus::IDLE && (!settled || changed || state_.status != s.status);
        state_ = std::move(s);
        if (record) {
          history_.push_back({state_.time, state_.error, state_.objective});
          if (history_.size() > options_.history_limit) history_.erase(history_.begin());
        }
      }
      state_cv_.notify_all();
      if (settled || parked || wait_for_path || done) {
        // nothing to compute until a target changes or the path needs its next cycle
        const double pause = settled ? options_.idle_wait : dt / options_.clock_rate;
        std::unique_lock<std::mutex> lock(staged_mutex_);
        wake_cv_.wait_for(lock, std::chrono::duration<double>(pause),
                          [&] { return stop_requested_.load() || staged_version_ != applied_version_ || !twin_requests_.empty(); });
      }
    }
  } catch (const std::exception& e) {
    // what() of a Python exception takes the GIL: call it before taking our lock
    const std::string message = e.what();
    std::lock_guard<std::mutex> lock(state_mutex_);
    error_ = message;
    state_.status = ControlStatus::FAILED;
    state_.status_text = std::string(to_string(ControlStatus::FAILED)) + ": " + message;
  }
  if (path_scene_) path_scene_->set_interrupt(nullptr);  // it refers to this run's path
  {
    std::lock_guard<std::mutex> lock(state_mutex_);  // no lost wake-up for wait_settled
    running_ = false;
  }
  serve_twin_requests(path_scene_.get());  // requests made before it stopped
  state_cv_.notify_all();
}

}  // namespace pliant
