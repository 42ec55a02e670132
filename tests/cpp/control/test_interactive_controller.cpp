// The interactive controller on a small two-armed robot holding a bar: the published path stays
// within its limits, the object is followed along it, the status words say what happened, and
// restore() returns to an earlier state. Also ShapeScene's twin and continuation.
#include "control/two_arm_bar.hpp"

#include <pliant/control/interactive_controller.hpp>
#include <pliant/control/joint_limit_barrier.hpp>

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <thread>

namespace pliant {
namespace {

using testing::bar_scene;
using testing::middle_node;

// the controller options these tests run: Levenberg-Marquardt steps
ControllerOptions gauss_newton_options() {
  ControllerOptions o;
  o.optimizer.method = OptimizerMethod::GAUSS_NEWTON;
  return o;
}

// where a node is now, raised by dz (m)
Vec3 raised(const ShapeScene& scene, Index node, double dz) {
  return scene.positions().segment<3>(3 * node) + Vec3(0.0, 0.0, dz);
}

// start the controller and ask for the bar's middle node dz (m) higher; returns that target
// (taken before the start: the running thread then writes the scene)
Vec3 start_lifting_the_middle(InteractiveController& ctl, const ShapeScene& scene, double dz) {
  const Index node = middle_node(scene);
  const Vec3 target = raised(scene, node, dz);
  ctl.start();
  ctl.set_target(node, target);
  return target;
}

TEST(ShapeScene, TwinIsIndependentAndFollowStaysOnTheBranch) {
  auto scene = bar_scene();
  auto twin = scene->twin();
  EXPECT_EQ(twin->theta(), scene->theta());
  EXPECT_EQ(twin->positions(), scene->positions());
  VecX theta(4);
  theta << 0.1, 0.2, 0.05, -0.2;  // lift both ends, the left more, and tilt them into an arch
  auto fine = scene->twin();
  const PathStepSummary step = twin->follow(theta, 0.02);
  EXPECT_TRUE(step.reached);
  EXPECT_EQ(step.pieces, 10);
  // on a smooth branch the first-order prediction is off by O(piece^2): millimetres at most, and
  // four times less for pieces half as long
  EXPECT_LT(step.max_correction, 1e-3);
  const PathStepSummary half = fine->follow(theta, 0.01);
  EXPECT_EQ(half.pieces, 20);
  EXPECT_LT(half.max_correction, 0.35 * step.max_correction);
  EXPECT_EQ(scene->theta(), VecX::Zero(4));  // the original did not move
  ASSERT_TRUE(scene->solve(theta).converged());
  EXPECT_LT(max_node_distance(scene->positions(), twin->positions()), 1e-6);
  EXPECT_THROW(twin->follow(VecX::Zero(3), 0.02), std::invalid_argument);
  EXPECT_THROW(twin->follow(theta, 0.0), std::invalid_argument);
}

struct Samples {
  std::vector<ControllerState> samples;
};

// Sample the controller's state every 2 ms for at most `seconds`, until it settles.
Samples sample_until_settled(InteractiveController& ctl, double seconds) {
  Samples r;
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    ControllerState s = ctl.state();
    const bool settled = (s.status == ControlStatus::CONVERGED || s.status == ControlStatus::BEST_REACHABLE) &&
                         s.target_version == ctl.target_version();
    r.samples.push_back(std::move(s));
    if (settled && r.samples.size() > 5) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return r;
}

void expect_within_limits(const Samples& run, const PathLimits& lim) {
  const ControllerState* prev = nullptr;
  double max_speed = 0.0;
  for (const ControllerState& s : run.samples) {
    if (prev != nullptr && s.time > prev->time) {
      const VecX v = (s.theta - prev->theta) / (s.time - prev->time);
      max_speed = std::max(max_speed, v.cwiseAbs().cwiseQuotient(lim.max_velocity).maxCoeff());
    }
    if (prev == nullptr || s.time > prev->time) prev = &s;
  }
  EXPECT_LE(max_speed, 1.0 + 1e-9);
  EXPECT_GT(max_speed, 0.05);  // it did move
}

TEST(InteractiveController, PublishesAPathWithinItsLimitsAndSettlesOnReachableTargets) {
  auto scene = bar_scene();
  ControllerOptions opt = gauss_newton_options();
  InteractiveController ctl(scene, {}, nullptr, opt);
  EXPECT_FALSE(ctl.wait_settled(0.1));  // not started: never "settled"
  start_lifting_the_middle(ctl, *scene, 0.03);
  const Samples run = sample_until_settled(ctl, 20.0);
  const ControllerState last = run.samples.back();
  EXPECT_EQ(last.status, ControlStatus::CONVERGED) << last.status_text;
  EXPECT_EQ(last.status_text, "converged");
  EXPECT_LE(last.error, opt.target_tolerance);
  EXPECT_FALSE(last.moving);
  EXPECT_EQ(last.theta, last.goal);
  expect_within_limits(run, ctl.path_limits());
  // intermediate samples were "working", with the robot on its way
  EXPECT_EQ(run.samples[run.samples.size() / 2].status, ControlStatus::WORKING);
  EXPECT_TRUE(ctl.wait_settled(5.0));
  // the published x is an equilibrium at the published theta on the path's branch
  auto check = scene->twin();
  check->set_state(last.theta, last.x);
  EXPECT_TRUE(check->solve(last.theta).converged());
  EXPECT_LT(max_node_distance(check->positions(), last.x), 1e-6);
  EXPECT_GT(last.stability_margin, 0.0);
  ctl.stop();
  // the scene is left where the robot is
  EXPECT_EQ(scene->theta(), last.theta);
}

TEST(InteractiveController, SaysWhatHoldsAnUnreachableTarget) {
  {  // out of reach: 1 m above the bar, for arms (no wrists) that reach up short of their limits
    auto scene = bar_scene(3.0, false);
    ControllerOptions opt = gauss_newton_options();
    InteractiveController ctl(scene, {}, nullptr, opt);
    start_lifting_the_middle(ctl, *scene, 1.0);
    const ControllerState last = sample_until_settled(ctl, 30.0).samples.back();
    EXPECT_EQ(last.status, ControlStatus::BEST_REACHABLE) << last.status_text;
    EXPECT_EQ(last.active_constraint, ActiveConstraint::REACH);
    EXPECT_EQ(last.status_text, "best reachable (reach)");
    ctl.stop();
  }
  {  // the shoulders can lift the hands by 1.5 cm only: lifting the bar's middle by 5 cm needs more
    auto scene = bar_scene(0.05);
    ControllerOptions opt = gauss_newton_options();
    auto limits = std::make_shared<JointLimitBarrier>(scene->robot().lower_limits(), scene->robot().upper_limits());
    InteractiveController ctl(scene, {limits}, nullptr, opt);
    start_lifting_the_middle(ctl, *scene, 0.05);
    const ControllerState last = sample_until_settled(ctl, 30.0).samples.back();
    EXPECT_EQ(last.status, ControlStatus::BEST_REACHABLE) << last.status_text;
    EXPECT_EQ(last.active_constraint, ActiveConstraint::JOINT_LIMIT) << last.status_text;
    EXPECT_NE(last.status_text.find("j1_"), std::string::npos) << last.status_text;
    ctl.stop();
  }
}

TEST(InteractiveController, StopsWhereThePathFindsNoEquilibriumAndSaysSo) {
  // where statics finds no equilibrium along the path (the object would snap or buckle), the
  // path holds where the object was last solved; the optimizer tries once more from there, then
  // stops: "best reachable (stability)", the path at rest, not retried every cycle
  VecX reached;
  {
    auto scene = bar_scene();
    InteractiveController ctl(scene, {}, nullptr, gauss_newton_options());
    start_lifting_the_middle(ctl, *scene, 0.03);
    const ControllerState last = sample_until_settled(ctl, 20.0).samples.back();
    ASSERT_EQ(last.status, ControlStatus::CONVERGED) << last.status_text;
    reached = last.theta;
  }
  auto scene = bar_scene();
  const VecX start = scene->theta();
  const Index node = middle_node(*scene);
  const Vec3 rest = scene->positions().segment<3>(3 * node);
  const double allowed = 0.4 * (reached - start).cwiseAbs().maxCoeff();
  auto fails_at = [start, allowed](const VecX& q) { return (q - start).cwiseAbs().maxCoeff() > allowed; };
  InteractiveController ctl(scene, {}, nullptr, gauss_newton_options());
  ctl.set_path_fault(fails_at);
  start_lifting_the_middle(ctl, *scene, 0.03);
  const Samples run = sample_until_settled(ctl, 30.0);
  const ControllerState last = run.samples.back();
  EXPECT_EQ(last.status, ControlStatus::BEST_REACHABLE) << last.status_text;
  EXPECT_EQ(last.active_constraint, ActiveConstraint::STABILITY);
  EXPECT_EQ(last.status_text, "best reachable (stability)");
  EXPECT_EQ(last.path_failures, 2);  // the first, and the optimizer's second try from the path's state
  EXPECT_FALSE(last.moving);
  EXPECT_EQ(last.goal, last.theta);  // the robot heads nowhere the object was not solved
  EXPECT_GT(last.error, 0.005);
  for (const ControllerState& s : run.samples) EXPECT_FALSE(fails_at(s.theta));  // every sample solved
  expect_within_limits(run, ctl.path_limits());
  // the published x is the equilibrium there
  auto check = scene->twin();
  check->set_state(last.theta, last.x);
  EXPECT_TRUE(check->solve(last.theta).converged());
  EXPECT_LT(max_node_distance(check->positions(), last.x), 1e-6);
  // and an edit back into what the object can follow is followed
  ctl.set_target(node, rest);
  const ControllerState back = sample_until_settled(ctl, 30.0).samples.back();
  EXPECT_EQ(back.status, ControlStatus::CONVERGED) << back.status_text;
  EXPECT_EQ(back.path_failures, 2);
  ctl.stop();
}

// A state to return to: the controller started, the middle node lifted 2 cm and settled there.
struct Lifted {
  Index node;
  Vec3 first;         // the middle node's target
  ControllerState a;  // the settled state
  VecXi nodes;        // {node} and {first}, as restore() takes them
  MatX3 targets;
};

Lifted lift_and_settle(InteractiveController& ctl, const ShapeScene& scene) {
  Lifted l;
  l.node = middle_node(scene);
  l.first = start_lifting_the_middle(ctl, scene, 0.02);
  l.a = sample_until_settled(ctl, 20.0).samples.back();
  l.nodes = VecXi::Constant(1, l.node);
  l.targets = l.first.transpose();
  return l;
}

TEST(InteractiveController, RestoreReturnsToAnEarlierState) {
  auto scene = bar_scene();
  ControllerOptions opt = gauss_newton_options();
  InteractiveController ctl(scene, {}, nullptr, opt);
  const auto [node, first, a, nodes, targets] = lift_and_settle(ctl, *scene);
  ASSERT_EQ(a.status, ControlStatus::CONVERGED) << a.status_text;
  ctl.set_target(node, first + Vec3(0.0, 0.0, -0.04));
  const ControllerState b = sample_until_settled(ctl, 20.0).samples.back();
  ASSERT_GT((b.theta - a.theta).cwiseAbs().maxCoeff(), 1e-2);
  ctl.restore(a.theta, a.x, nodes, targets, MatX3(0, 3));
  const Samples back = sample_until_settled(ctl, 20.0);
  const ControllerState c = back.samples.back();
  EXPECT_EQ(c.status, ControlStatus::CONVERGED) << c.status_text;
  // back where it was (the optimizer may polish the restored state a little further)
  EXPECT_LE(c.error, a.error + 1e-5);
  EXPECT_LT((c.theta - a.theta).cwiseAbs().maxCoeff(), 0.02);
  EXPECT_LT(max_node_distance(c.x, a.x), 2e-3);
  EXPECT_EQ(c.snap_throughs, 0);
  expect_within_limits(back, ctl.path_limits());  // the way back, too, is a path
  EXPECT_THROW(ctl.restore(a.theta, VecX::Zero(3), nodes, targets, MatX3(0, 3)), std::invalid_argument);
  VecX outside = a.theta;
  outside[0] = 5.0;
  EXPECT_THROW(ctl.restore(outside, a.x, nodes, targets, MatX3(0, 3)), std::invalid_argument);
  ctl.stop();
}

TEST(InteractiveController, ARestoreWhileMovingBrakesThenReturnsAndANewEditAbandonsIt) {
  auto scene = bar_scene();
  ControllerOptions opt = gauss_newton_options();
  InteractiveController ctl(scene, {}, nullptr, opt);
  const auto [node, first, a, nodes, targets] = lift_and_settle(ctl, *scene);
  ASSERT_EQ(a.status, ControlStatus::CONVERGED) << a.status_text;
  // undo while the robot is on its way to a far target: it comes to rest, then goes back
  ctl.set_target(node, first + Vec3(0.0, 0.0, -0.06));
  Samples run;
  for (int k = 0; k < 5000 && !ctl.state().moving; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  std::this_thread::sleep_for(std::chrono::milliseconds(150));
  const ControllerState moving = ctl.state();
  ASSERT_TRUE(moving.moving);
  ctl.restore(a.theta, a.x, nodes, targets, MatX3(0, 3));
  const Samples back = sample_until_settled(ctl, 20.0);
  const ControllerState c = back.samples.back();
  EXPECT_EQ(c.status, ControlStatus::CONVERGED) << c.status_text;
  EXPECT_LE(c.error, a.error + 1e-5);
  EXPECT_LT(max_node_distance(c.x, a.x), 1e-3);  // the optimizer may polish the restored state a little
  EXPECT_EQ(c.snap_throughs, 0);
  EXPECT_EQ(c.unplanned_returns, 0);
  EXPECT_FALSE(c.planning);
  expect_within_limits(back, ctl.path_limits());
  // the velocity published never jumps by more than the acceleration limit allows between samples
  for (size_t k = 1; k < back.samples.size(); ++k) {
    const ControllerState &p = back.samples[k - 1], &s = back.samples[k];
    if (s.time <= p.time) continue;
    const VecX dv = (s.velocity - p.velocity).cwiseAbs();
    const VecX allowed = ctl.path_limits().max_acceleration * (s.time - p.time + 2 * opt.path_cycle);
    EXPECT_TRUE((dv.array() <= allowed.array() * (1.0 + 1e-9)).all()) << "at t = " << s.time;
  }
  // a restore, and at once a new edit: the way back is abandoned for the edit
  ctl.set_target(node, first + Vec3(0.0, 0.0, -0.04));
  const ControllerState d = sample_until_settled(ctl, 20.0).samples.back();
  ASSERT_EQ(d.status, ControlStatus::CONVERGED) << d.status_text;
  ctl.restore(a.theta, a.x, nodes, targets, MatX3(0, 3));
  const Vec3 other = first + Vec3(0.0, 0.0, 0.01);
  ctl.set_target(node, other);
  const ControllerState e = sample_until_settled(ctl, 20.0).samples.back();
  EXPECT_EQ(e.status, ControlStatus::CONVERGED) << e.status_text;
  EXPECT_LT((e.x.segment<3>(3 * node) - other).norm(), 1e-3);
  EXPECT_FALSE(e.planning);
  // stop() during a restore returns (the planner is told to give up), leaving the scene where the path is
  ctl.restore(d.theta, d.x, nodes, targets, MatX3(0, 3));
  ctl.stop();
  EXPECT_FALSE(ctl.running());
  auto check = scene->twin();
  EXPECT_TRUE(check->solve(scene->theta()).converged());
  EXPECT_LT(max_node_distance(check->positions(), scene->positions()), 1e-6);
}

// A term whose every evaluation throws: the thread dies at its first step.
class ThrowingTerm final : public ObjectiveTerm {
 public:
  std::string name() const override { return "throwing"; }
  bool depends_on_x() const override { return false; }
  double value(const VecX&, const VecX&) const override { throw std::runtime_error("this term is broken"); }
  void add_gradient(const VecX&, const VecX&, VecX&, VecX&) const override { throw std::runtime_error("this term is broken"); }
};

TEST(InteractiveController, ADeadThreadIsFailedWithItsErrorNotSettled) {
  auto scene = bar_scene();
  ControllerOptions opt = gauss_newton_options();
  InteractiveController ctl(scene, {std::make_shared<ThrowingTerm>()}, nullptr, opt);
  start_lifting_the_middle(ctl, *scene, 0.02);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(ctl.wait_settled(10.0));
  // it returned because the thread died, not at the timeout
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 5.0);
  EXPECT_FALSE(ctl.running());
  EXPECT_FALSE(ctl.settled());
  const ControllerState s = ctl.state();
  EXPECT_EQ(s.status, ControlStatus::FAILED);
  EXPECT_NE(s.status_text.find("this term is broken"), std::string::npos) << s.status_text;
  EXPECT_NE(ctl.last_error().find("this term is broken"), std::string::npos);
  ctl.stop();
  // a clean run, stopped: not settled, and no error
  InteractiveController ok(scene, {}, nullptr, opt);
  ok.start();
  EXPECT_TRUE(ok.wait_settled(10.0));
  ok.stop();
  EXPECT_FALSE(ok.wait_settled(0.1));
  EXPECT_TRUE(ok.last_error().empty());
}

TEST(InteractiveController, AControllerMadeWhileAnotherRunsStartsWhereThatOneStopped) {
  // the GUI's optimizer switch: the next controller is built while the first still runs on the
  // scene (the thread sanitizer run checks that the constructor reads none of its state)
  auto scene = bar_scene();
  ControllerOptions opt = gauss_newton_options();
  InteractiveController first(scene, {}, nullptr, opt);
  const Vec3 target = start_lifting_the_middle(first, *scene, 0.02);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));  // let it work on the scene meanwhile
  opt.optimizer.method = OptimizerMethod::LBFGS;
  InteractiveController second(scene, {}, nullptr, opt);
  EXPECT_EQ(second.state().theta.size(), 0);  // no snapshot before start()
  ASSERT_TRUE(first.wait_settled(20.0));
  const ControllerState last = first.state();
  first.stop();
  second.start();
  EXPECT_EQ(second.state().theta, last.theta);
  EXPECT_EQ(second.state().x, last.x);
  second.set_target(middle_node(*scene), target);
  EXPECT_TRUE(second.wait_settled(20.0));
  EXPECT_LE(second.state().error, opt.target_tolerance);
  second.stop();
}

// wait until the controller's published state satisfies `done` (true) or `seconds` pass (false)
template <class Done>
bool wait_for_state(const InteractiveController& ctl, double seconds, Done done) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    if (done(ctl.state())) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return false;
}

TEST(InteractiveController, NewParametersResolveTheObjectWhereTheRobotIsAndItRetargets) {
  auto scene = bar_scene();
  const SceneParameters model = scene->parameters();
  SceneParameters softer = model;
  softer.materials[0].youngs_modulus *= 0.5;  // the real foam, say, half as stiff: it sags more
  std::atomic<bool> fail_path{false};
  InteractiveController ctl(scene, {}, nullptr, gauss_newton_options());
  ctl.set_path_fault([&fail_path](const VecX&) { return fail_path.load(); });
  const Lifted l = lift_and_settle(ctl, *scene);
  ASSERT_EQ(l.a.status, ControlStatus::CONVERGED) << l.a.status_text;
  EXPECT_EQ(l.a.parameters_version, 0);

  ctl.set_parameters(softer);
  EXPECT_EQ(ctl.parameters_staged(), 1);
  // first the object re-solved where the robot is: the same joints, the softer bar's sag
  ControllerState first;
  ASSERT_TRUE(wait_for_state(ctl, 10.0, [&](const ControllerState& s) {
    first = s;
    return s.parameters_version == 1;
  }));
  EXPECT_TRUE(first.parameters_error.empty()) << first.parameters_error;
  EXPECT_LT((first.theta - l.a.theta).cwiseAbs().maxCoeff(), 0.021);  // at most one continuation piece on
  EXPECT_GT(max_node_distance(first.x, l.a.x), 5e-4);
  // then the optimizer re-targets under the new model and meets the target again
  const ControllerState last = sample_until_settled(ctl, 30.0).samples.back();
  EXPECT_EQ(last.status, ControlStatus::CONVERGED) << last.status_text;
  EXPECT_EQ(last.parameters_version, 1);
  EXPECT_GT((last.theta - l.a.theta).cwiseAbs().maxCoeff(), 1e-3);  // the robot moved to make up for it
  auto check = scene->twin();  // the published x balances the softer bar's forces
  ASSERT_TRUE(check->set_parameters(softer).converged());
  check->set_state(last.theta, last.x);
  ASSERT_TRUE(check->solve(last.theta).converged());
  EXPECT_LT(max_node_distance(check->positions(), last.x), 1e-6);
  // a scene at the published state, made while the controller runs (e.g. for the next fit)
  const auto published = ctl.published_twin();
  EXPECT_EQ(published->theta(), last.theta);
  EXPECT_LT(max_node_distance(published->positions(), last.x), 1e-12);
  EXPECT_EQ(published->parameters().materials[0].youngs_modulus, softer.materials[0].youngs_modulus);

  // parameters the object has no equilibrium under (here: statics along the path made to fail)
  // are refused with a reason, and the previous ones kept
  fail_path = true;
  SceneParameters stiffer = model;
  stiffer.materials[0].youngs_modulus *= 3.0;
  ctl.set_parameters(stiffer);
  ASSERT_TRUE(wait_for_state(ctl, 10.0, [](const ControllerState& s) { return !s.parameters_error.empty(); }));
  const ControllerState refused = ctl.state();
  EXPECT_EQ(refused.parameters_version, 1);
  EXPECT_NE(refused.parameters_error.find("no equilibrium at the published joints"), std::string::npos)
      << refused.parameters_error;
  EXPECT_LT(max_node_distance(refused.x, last.x), 1e-9);
  fail_path = false;

  SceneParameters bad = model;
  bad.grip_offsets.pop_back();
  EXPECT_THROW(ctl.set_parameters(bad), std::invalid_argument);
  bad = model;
  bad.materials[0].youngs_modulus = -1.0;
  EXPECT_THROW(ctl.set_parameters(bad), std::invalid_argument);
  ctl.stop();
  EXPECT_LT(max_node_distance(scene->positions(), ctl.state().x), 1e-12);
  EXPECT_EQ(ctl.published_twin()->theta(), scene->theta());  // stopped: a twin of the scene
}

TEST(InteractiveController, RejectsBadOptionsByName) {
  auto scene = bar_scene();
  auto expect_bad = [&](ControllerOptions o, const char* word) {
    try {
      InteractiveController ctl(scene, {}, nullptr, o);
      FAIL() << word;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(word), std::string::npos) << e.what();
    }
  };
  ControllerOptions o;
  o.lead_time = -1;
  expect_bad(o, "lead_time");
  o = {};
  o.clock_rate = 0;
  expect_bad(o, "clock_rate");
  o = {};
  o.path_limits = PathLimits{VecX::Constant(4, -1.0), VecX::Constant(4, 1.0)};
  expect_bad(o, "max_velocity");
  o = {};
  o.regularization = std::nan("");
  expect_bad(o, "regularization");
  o = {};
  o.stall_window = -1;
  expect_bad(o, "stall_window");
  o = {};
  o.stall_fraction = 1.0;
  expect_bad(o, "stall_fraction");
}

}  // namespace
}  // namespace pliant
