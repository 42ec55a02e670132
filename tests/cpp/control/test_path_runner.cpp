// PathRunner: the published path's motion and the solves along it depend only on the route and
// the number of cycles, not on how the cycles are batched (a controller thread busy for a while
// catches up in one call), so a plan simulated ahead is the motion the live path then makes.
#include "control/two_arm_bar.hpp"

#include <pliant/control/path_runner.hpp>

#include <gtest/gtest.h>

#include <random>

namespace pliant {
namespace {

using testing::bar_scene;

JointPath path_at_rest(const ShapeScene& scene) {
  const RobotModel& robot = scene.robot();
  JointPath path(PathLimits::from_robot(robot), robot.lower_limits(), robot.upper_limits(), 0.004);
  path.reset(scene.theta());
  return path;
}

TEST(PathRunner, TheSameMotionAndSolvesHoweverTheCyclesAreBatched) {
  auto scene = bar_scene();
  VecX a(4), b(4);
  a << 0.15, 0.25, 0.05, -0.2;
  b << -0.05, 0.1, -0.1, 0.1;
  auto one = scene->twin(), batched = scene->twin();
  PathRunner r1(path_at_rest(*scene), *one, 0.02, 0.1);
  PathRunner r2(path_at_rest(*scene), *batched, 0.02, 0.1);
  // start moving toward a, then a route that first stops, then passes a on its way to b
  r1.head_for(a);
  r2.head_for(a);
  r1.advance(40);
  r2.advance(40);
  const VecX hold = r1.path().position();
  r1.follow_route({hold, a, b}, true);
  r2.follow_route({hold, a, b}, true);
  std::mt19937 rng(3);
  std::uniform_int_distribution<long> batch(1, 120);
  const double max_cycle_step = (r1.path().limits().max_velocity * r1.path().cycle_time()).maxCoeff();
  int solves1 = 0, solves2 = 0;
  bool stopped = false;
  VecX last_sample = one->theta();
  while (!r1.arrived()) {
    const PathRunner::Cycles c = r1.advance(1);
    solves1 += c.solves;
    EXPECT_TRUE(c.reached);
    // every solve is at a point of the path, at most a piece from the last
    if (c.solves > 0) {
      EXPECT_EQ(one->theta(), r1.path().position());
      EXPECT_LE((one->theta() - last_sample).cwiseAbs().maxCoeff(), 0.02 + max_cycle_step);
      last_sample = one->theta();
    }
    stopped = stopped || (r1.path().at_rest() && r1.path().position() == hold);
    ASSERT_LT(r1.cycles(), 40 + 20000);
  }
  while (!r2.arrived()) {
    solves2 += r2.advance(batch(rng)).solves;
    ASSERT_LT(r2.cycles(), 40 + 20000 + 200);
  }
  r1.advance(r2.cycles() - r1.cycles());  // the batched run ends up to a batch later, at rest
  EXPECT_TRUE(stopped);  // it came to rest on the route's first point before turning
  EXPECT_EQ(r1.path().position(), b);
  EXPECT_EQ(one->theta(), b);
  EXPECT_GT(solves1, 10);
  EXPECT_EQ(solves1, solves2);
  EXPECT_EQ(batched->theta(), one->theta());
  EXPECT_EQ(batched->positions(), one->positions());  // bit for bit
  EXPECT_EQ(r2.sample_time(), r1.sample_time());
  EXPECT_EQ(r1.sample_velocity(), VecX::Zero(4));
}

TEST(PathRunner, TheSampleTrailsThePathByLessThanAPieceAndIsNowAtRest) {
  auto scene = bar_scene();
  VecX a(4);
  a << 0.3, 0.3, 0.0, 0.0;
  PathRunner r(path_at_rest(*scene), *scene, 0.02, 0.1);
  r.head_for(a);
  double last_time = 0.0;
  while (!r.arrived()) {
    r.advance(1);
    const double dt = r.cycles() * r.path().cycle_time() - r.sample_time();
    EXPECT_GE(dt, -1e-12);
    EXPECT_GE(r.sample_time(), last_time);  // sample times never go back
    last_time = r.sample_time();
    EXPECT_LT((r.path().position() - scene->theta()).cwiseAbs().maxCoeff(), 0.02);
    ASSERT_LT(r.cycles(), 20000);
  }
  r.advance(25);
  EXPECT_DOUBLE_EQ(r.sample_time(), r.cycles() * r.path().cycle_time());
  EXPECT_THROW(r.follow_route({}, false), std::invalid_argument);
  EXPECT_THROW(PathRunner(path_at_rest(*scene), *scene, 0.0, 0.1), std::invalid_argument);
}

TEST(PathRunner, AFailedFollowHoldsThePathWhereTheObjectWasLastSolved) {
  // a follow that finds no equilibrium is not retried every cycle, and the path (which the
  // robot follows) turns back to the last solved joints instead of running on unsolved
  auto scene = bar_scene();
  VecX a(4);
  a << 0.3, 0.3, 0.0, 0.0;
  bool fail = false;
  scene->set_interrupt([&] { return fail; });  // an interrupted solve fails its follow
  PathRunner r(path_at_rest(*scene), *scene, 0.02, 0.1);
  r.head_for(a);
  while (r.path().position() == scene->theta() || r.path().at_rest()) ASSERT_TRUE(r.advance(1).reached);
  ASSERT_LT(r.advance(60).solves, 60);  // moving, solved every few cycles
  fail = true;
  const VecX solved = scene->theta();
  const long before = r.cycles();
  const PathRunner::Cycles c = r.advance(500);
  EXPECT_FALSE(c.reached);
  EXPECT_EQ(c.solves, 1);
  EXPECT_LT(r.cycles() - before, 10);  // it returned at the failure, not after 500 cycles
  EXPECT_TRUE(r.holding());
  EXPECT_EQ(r.goal(), scene->theta());
  EXPECT_LE((scene->theta() - solved).cwiseAbs().maxCoeff(), 0.02 + 1e-12);
  int solves = 0;
  for (int k = 0; k < 5000 && r.holding(); ++k) solves += r.advance(1).solves;
  EXPECT_EQ(solves, 0);  // no retry while it heads back
  EXPECT_FALSE(r.holding());
  EXPECT_TRUE(r.path().at_rest());
  EXPECT_EQ(r.path().position(), scene->theta());  // at rest where the object is solved
  fail = false;
  r.head_for(a);
  for (int k = 0; k < 20000 && !r.arrived(); ++k) EXPECT_TRUE(r.advance(1).reached);
  EXPECT_EQ(scene->theta(), a);
}

}  // namespace
}  // namespace pliant
