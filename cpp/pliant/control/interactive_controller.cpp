#include "interactive_controller.hpp"

#include <pliant/common/errors.hpp>
#include <pliant/common/timer.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace pliant {

InteractiveController::InteractiveController(std::shared_ptr<ShapeScene> scene,
                                             std::vector<std::shared_ptr<ObjectiveTerm>> extra_terms,
                                             std::shared_ptr<CenterlineTarget> centerline, const ControllerOptions& options)
    : scene_(std::move(scene)), options_(options), centerline_(std::move(centerline)) {
  if (!scene_) throw_invalid("InteractiveController: scene is null");
  std::string why;
  if (!options.optimizer.is_valid(&why)) throw_invalid("InteractiveController: ", why);
  if (options.optimizer.method == OptimizerMethod::IPOPT)
    throw_invalid("InteractiveController: Ipopt cannot run step by step; use bfgs, lbfgs or gauss_newton");
  if (!(options.smoothness_weight >= 0) || !(options.idle_wait > 0))
    throw_invalid("InteractiveController: smoothness_weight must be >= 0 and idle_wait > 0");
  if (!(options.interrupt_after >= 0) || !std::isfinite(options.interrupt_after))
    throw_invalid("InteractiveController: interrupt_after must be a finite number of seconds >= 0");
  node_targets_ = std::make_shared<NodeTargets>(scene_->mesh().num_nodes(), VecXi(0), MatX3(0, 3), 1.0);
  objective_.add_term(node_targets_);
  if (centerline_) objective_.add_term(centerline_);
  for (auto& t : extra_terms) objective_.add_term(t);
  if (options.smoothness_weight > 0) {
    smoothness_ = std::make_shared<Smoothness>(scene_->theta(), options.smoothness_weight);
    objective_.add_term(smoothness_);
  }
  state_.theta = scene_->theta();
  state_.x = scene_->positions();
  state_.error = std::numeric_limits<double>::quiet_NaN();
}

InteractiveController::~InteractiveController() { stop(); }

void InteractiveController::start() {
  if (running_.load()) return;
  if (thread_.joinable()) thread_.join();
  stop_requested_ = false;
  running_ = true;
  {
    std::lock_guard<std::mutex> lock(state_mutex_);
    history_.clear();
    error_.clear();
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
  running_ = false;
}

void InteractiveController::set_target(Index node, const Vec3& target) {
  if (node < 0 || node >= scene_->mesh().num_nodes())
    throw_out_of_range("InteractiveController.set_target: node ", node, " outside [0, ", scene_->mesh().num_nodes(), ")");
  if (!target.allFinite()) throw_invalid("InteractiveController.set_target: the target of node ", node, " is not finite");
  std::lock_guard<std::mutex> lock(staged_mutex_);
  staged_targets_[node] = target;
  ++staged_version_;
  wake_cv_.notify_all();
}

void InteractiveController::set_targets(ConstRef<VecXi> nodes, ConstRef<MatX3> targets) {
  NodeTargets check(scene_->mesh().num_nodes(), nodes, targets, 1.0);  // validates
  std::lock_guard<std::mutex> lock(staged_mutex_);
  staged_targets_.clear();
  for (Index k = 0; k < nodes.size(); ++k) staged_targets_[nodes[k]] = targets.row(k).transpose();
  ++staged_version_;
  wake_cv_.notify_all();
}

bool InteractiveController::remove_target(Index node) {
  std::lock_guard<std::mutex> lock(staged_mutex_);
  const bool had = staged_targets_.erase(node) > 0;
  if (had) ++staged_version_;
  wake_cv_.notify_all();
  return had;
}

void InteractiveController::clear_targets() {
  std::lock_guard<std::mutex> lock(staged_mutex_);
  staged_targets_.clear();
  ++staged_version_;
  wake_cv_.notify_all();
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
  ++staged_version_;
  wake_cv_.notify_all();
}

void InteractiveController::apply_pending() {
  std::lock_guard<std::mutex> lock(staged_mutex_);
  if (staged_version_ == applied_version_) return;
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
  applied_version_ = staged_version_;
}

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

bool InteractiveController::wait_converged(double timeout) const {
  std::unique_lock<std::mutex> lock(state_mutex_);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout);
  return state_cv_.wait_until(lock, deadline, [&] {
    std::lock_guard<std::mutex> staged(staged_mutex_);
    return (state_.converged && state_.target_version == staged_version_) || !running_.load();
  });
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
  try {
    ReducedProblem problem(*scene_, objective_);
    auto opt = make_theta_optimizer(options_.optimizer);
    bool started = false, converged = false;
    long iterations = 0, interrupted = 0;
    while (!stop_requested_.load()) {
      const long before = applied_version_;
      apply_pending();
      const bool changed = applied_version_ != before;
      fired = false;
      step_started = clock.seconds();
      if (changed || !started) {
        if (smoothness_) smoothness_->set_reference(scene_->theta());
        started = started ? opt->refresh(problem) : opt->start(problem, scene_->theta());
        if (!started && fired) continue;  // try again with what is staged now (or stop)
        if (!started) throw std::runtime_error("statics failed at the controller's configuration");
        opt->reset_memory();
        converged = false;
      }
      if (!converged) {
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
        converged = s != OptimizerStatus::MAX_ITERATIONS;  // converged, or nothing more to gain now
      }
      // publish: the optimizer's point is always within the limits (steps are projected)
      {
        std::lock_guard<std::mutex> lock(state_mutex_);
        state_.theta = opt->theta();
        state_.x = scene_->positions();
        state_.error = problem.mean_error();
        state_.objective = opt->value();
        state_.iterations = iterations;
        state_.statics_solves = scene_->statics_solves() - solves0;
        state_.time = clock.seconds();
        state_.converged = converged;
        state_.target_version = applied_version_;
        if (!converged || changed) {
          history_.push_back({state_.time, state_.error, state_.objective});
          if (history_.size() > options_.history_limit) history_.erase(history_.begin());
        }
      }
      state_cv_.notify_all();
      if (converged) {
        // idle until a target changes or stop is requested
        std::unique_lock<std::mutex> lock(staged_mutex_);
        wake_cv_.wait_for(lock, std::chrono::duration<double>(options_.idle_wait),
                          [&] { return stop_requested_.load() || staged_version_ != applied_version_; });
      }
    }
  } catch (const std::exception& e) {
    // what() of a Python exception takes the GIL: call it before taking our lock
    const std::string message = e.what();
    std::lock_guard<std::mutex> lock(state_mutex_);
    error_ = message;
  }
  {
    std::lock_guard<std::mutex> lock(state_mutex_);  // no lost wake-up for wait_converged
    running_ = false;
  }
  state_cv_.notify_all();
}

}  // namespace pliant
