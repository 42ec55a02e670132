// End to end on 127.0.0.1: the streamer's socket threads against the simulated YuMi controller
// at 250 Hz. Assertions are on counts and limits; time bounds are generous (loaded 2-core CI).
// The simulator checks every reference it receives against the hard limits, and estimates the
// references' velocity and acceleration from their controller-time stamps (header.tm), so limit
// checks do not depend on network timing.

#include "stream/stream_test_utils.hpp"

#include <pliant/stream/egm_streamer.hpp>
#include <pliant/stream/simulated_controller.hpp>

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <functional>
#include <thread>
#include <vector>

namespace pliant {
namespace {

using testing::FakeController;
using testing::Joints7;
using testing::loopback_config;
using testing::robot_message;
using testing::wait_until;

using Theta = std::array<double, kYumiJoints>;

Theta home14() {
  Theta t;
  const auto l = yumi_home_pose(Arm::LEFT), r = yumi_home_pose(Arm::RIGHT);
  std::copy(l.begin(), l.end(), t.begin());
  std::copy(r.begin(), r.end(), t.begin() + 7);
  return t;
}

// a step inside the limits from home; right arm mirrored (roll joints negated)
Theta step14(double scale = 1.0) {
  const double d[7] = {0.3, 0.2, -0.25, 0.2, -0.3, 0.3, 0.4};
  const bool roll[7] = {true, false, true, false, true, false, true};
  Theta t = home14();
  for (int j = 0; j < 7; ++j) {
    t[j] += scale * d[j];
    t[7 + j] += scale * (roll[j] ? -d[j] : d[j]);
  }
  return t;
}

struct Loopback {
  Loopback(SimConfig sim_config, const std::function<void(ChannelConfig&)>& tweak = {})
      : sim(prepare(sim_config)), streamer(streamer_config(sim, tweak)) {
    streamer.start();
    for (Arm a : {Arm::LEFT, Arm::RIGHT}) sim.set_sensor_port(a, streamer.channel(a).port());
    sim.start();
  }
  ~Loopback() {
    sim.stop();
    streamer.stop();
  }
  static SimConfig prepare(SimConfig c) {
    c.bind_address = c.sensor_address = "127.0.0.1";
    c.left.port = c.right.port = 0;
    return c;
  }
  static StreamerConfig streamer_config(const SimulatedController& sim, const std::function<void(ChannelConfig&)>& tweak) {
    StreamerConfig c;
    c.left = loopback_config(Arm::LEFT, sim.port(Arm::LEFT));
    c.right = loopback_config(Arm::RIGHT, sim.port(Arm::RIGHT));
    for (ChannelConfig* cc : {&c.left, &c.right}) {
      // this virtual machine stalls for up to ~0.2 s now and then: keep sessions and targets
      // alive across that unless a test is about the timeouts
      cc->session_timeout = 2.0;
      cc->target_timeout = 2.0;
    }
    if (tweak) {
      tweak(c.left);
      tweak(c.right);
    }
    return c;
  }
  const MotionLimits& limits(Arm a) { return streamer.channel(a).config().limits; }
  ChannelSnapshot snap(Arm a) { return streamer.channel(a).snapshot(); }
  SimArmStatus sim_arm(Arm a) { return sim.status().arms[static_cast<int>(a)]; }

  // Keep setting target (as an optimizer loop would, every 10 ms) until done() or timeout.
  bool follow(const Theta& target, const std::function<bool()>& done, double timeout) {
    return wait_until(
        [&] {
          streamer.set_target(target.data());
          return done();
        },
        timeout);
  }
  bool converged(const Theta& target, double tol) {
    const SimStatus s = sim.status();
    for (int a = 0; a < 2; ++a)
      for (int j = 0; j < 7; ++j)
        if (std::abs(s.arms[a].joints[j] - std::clamp(target[a * 7 + j], limits(Arm(a)).lower[j], limits(Arm(a)).upper[j])) > tol)
          return false;
    return true;
  }
  std::vector<StateEvent> events(Arm a) {
    StateEvent buf[256];
    const std::size_t n = streamer.channel(a).poll_events(buf, 256);
    return std::vector<StateEvent>(buf, buf + n);
  }

  SimulatedController sim;
  EgmStreamer streamer;
};

SimConfig sim_defaults() { return SimConfig::defaults(); }

// The safety invariants, whatever happened on the network.
void expect_safe(Loopback& lb) {
  for (Arm a : {Arm::LEFT, Arm::RIGHT}) {
    const MotionLimits& lim = lb.limits(a);
    const SimArmStatus s = lb.sim_arm(a);
    const ChannelSnapshot c = lb.snap(a);
    const char* arm = a == Arm::LEFT ? "left" : "right";
    EXPECT_EQ(s.limit_violations, 0u) << arm;
    EXPECT_EQ(s.bad_references, 0u) << arm;
    EXPECT_GT(s.monitor_samples, 10) << arm;
    for (int j = 0; j < 7; ++j) {
      EXPECT_LE(s.max_velocity[j], lim.max_velocity[j] * (1 + 1e-6) + 1e-9) << arm << " joint " << j + 1 << " (seen by the controller)";
      EXPECT_LE(s.max_acceleration[j], lim.max_acceleration[j] * (1 + 1e-6) + 1e-6) << arm << " joint " << j + 1 << " (seen by the controller)";
      EXPECT_LE(c.max_velocity[j], lim.max_velocity[j] * (1 + 1e-6) + 1e-9) << arm << " joint " << j + 1 << " (sent)";
      EXPECT_LE(c.max_acceleration[j], lim.max_acceleration[j] * (1 + 1e-6) + 1e-6) << arm << " joint " << j + 1 << " (sent)";
    }
  }
}

TEST(StreamLoopback, FollowsAStepWithoutOvershootAndConverges) {
  Loopback lb(sim_defaults());
  ASSERT_TRUE(wait_until([&] { return lb.snap(Arm::LEFT).in_session && lb.snap(Arm::RIGHT).in_session; }, 5.0));
  const Theta target = step14();
  ASSERT_TRUE(lb.follow(target, [&] { return lb.converged(target, 1e-3); }, 10.0));
  for (Arm a : {Arm::LEFT, Arm::RIGHT}) {
    const int o = static_cast<int>(a) * 7;
    const SimArmStatus s = lb.sim_arm(a);
    const ChannelSnapshot c = lb.snap(a);
    EXPECT_EQ(c.state, ChannelState::RUNNING);
    for (int j = 0; j < 7; ++j) {
      EXPECT_EQ(c.commanded[j], target[o + j]) << "lands exactly";
      const bool up = target[o + j] > home14()[o + j];
      if (up)
        EXPECT_LE(s.reference_max[j], target[o + j] + 1e-9) << "overshoot, joint " << j + 1;
      else
        EXPECT_GE(s.reference_min[j], target[o + j] - 1e-9) << "overshoot, joint " << j + 1;
    }
    EXPECT_EQ(c.counters.sessions, 1u);
    EXPECT_EQ(c.counters.malformed + c.counters.foreign + c.counters.unusable, 0u);
  }
  expect_safe(lb);
}

TEST(StreamLoopback, FollowsASineSweepWithinLimits) {
  Loopback lb(sim_defaults());
  ASSERT_TRUE(wait_until([&] { return lb.snap(Arm::LEFT).in_session && lb.snap(Arm::RIGHT).in_session; }, 5.0));
  const Theta h = home14();
  const double amplitude = 0.1, f0 = 0.2, f1 = 3.0, duration = 3.0;
  const double a_min = lb.limits(Arm::LEFT).max_acceleration[0];  // the smallest (joints 1-4)
  double slow_error = 0;
  int slow_samples = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (;;) {
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (t > duration) break;
    const double f = f0 + (f1 - f0) * t / duration;  // instantaneous frequency of the chirp
    const double phase = 2 * M_PI * (f0 * t + 0.5 * (f1 - f0) * t * t / duration);
    Theta target = h;
    for (int i = 0; i < 14; ++i) target[i] += (i % 2 ? -amplitude : amplitude) * std::sin(phase);
    lb.streamer.set_target(target.data());
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    if (amplitude * std::pow(2 * M_PI * f, 2) < 0.7 * a_min) {  // the limits allow tracking
      ++slow_samples;
      for (Arm a : {Arm::LEFT, Arm::RIGHT}) {
        const ChannelSnapshot c = lb.snap(a);
        for (int j = 0; j < 7; ++j)
          slow_error = std::max(slow_error, std::abs(c.commanded[j] - target[static_cast<int>(a) * 7 + j]));
      }
    }
  }
  EXPECT_GT(slow_samples, 10);
  EXPECT_LT(slow_error, 0.03);
  // at 3 Hz the target needs 35 rad/s^2: the generator runs at its acceleration limit
  for (Arm a : {Arm::LEFT, Arm::RIGHT})
    EXPECT_GT(lb.sim_arm(a).max_acceleration[0], 0.9 * lb.limits(a).max_acceleration[0]);
  ASSERT_TRUE(lb.follow(h, [&] { return lb.converged(h, 1e-3); }, 10.0));
  expect_safe(lb);
}

TEST(StreamLoopback, TargetsBeyondTheLimitsAreClamped) {
  SimConfig sc = sim_defaults();
  const ArmLimits& y = yumi_limits();
  for (int j = 0; j < 7; ++j) {
    sc.left.initial[j] = y.upper[j] - 0.05;
    sc.right.initial[j] = y.lower[j] + 0.05;
  }
  Loopback lb(sc);
  Theta target;
  for (int j = 0; j < 7; ++j) {
    target[j] = y.upper[j] + 1.0;
    target[7 + j] = y.lower[j] - 1.0;
  }
  EXPECT_EQ(lb.streamer.set_target(target.data()), 14);
  ASSERT_TRUE(lb.follow(target, [&] { return lb.converged(target, 1e-4); }, 10.0));
  for (int j = 0; j < 7; ++j) {
    EXPECT_EQ(lb.snap(Arm::LEFT).commanded[j], y.upper[j]);
    EXPECT_EQ(lb.snap(Arm::RIGHT).commanded[j], y.lower[j]);
    EXPECT_LE(lb.sim_arm(Arm::LEFT).reference_max[j], y.upper[j]);
    EXPECT_GE(lb.sim_arm(Arm::RIGHT).reference_min[j], y.lower[j]);
  }
  expect_safe(lb);
}

TEST(StreamLoopback, StaleTargetsStopAndHold) {
  Loopback lb(sim_defaults(), [](ChannelConfig& c) {
    c.target_timeout = 0.3;
    c.limits = MotionLimits::yumi(0.05, 0.5);  // slow: the target is far from reached when it goes stale
  });
  ASSERT_TRUE(wait_until([&] { return lb.snap(Arm::LEFT).in_session && lb.snap(Arm::RIGHT).in_session; }, 5.0));
  Theta target = home14();
  target[0] += 1.0;
  target[7] -= 1.0;
  lb.streamer.set_target(target.data());  // once, then silence from the "optimizer"
  ASSERT_TRUE(wait_until([&] { return lb.snap(Arm::LEFT).state == ChannelState::STALE; }, 5.0));
  ASSERT_TRUE(wait_until([&] { return lb.snap(Arm::LEFT).commanded_velocity[0] == 0.0 &&
                                      lb.snap(Arm::RIGHT).commanded_velocity[0] == 0.0; }, 5.0));
  const double held_l = lb.snap(Arm::LEFT).commanded[0], held_r = lb.snap(Arm::RIGHT).commanded[0];
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(lb.snap(Arm::LEFT).commanded[0], held_l);
  EXPECT_EQ(lb.snap(Arm::RIGHT).commanded[0], held_r);
  EXPECT_GT(std::abs(target[0] - held_l), 0.5);  // stopped well short of the target
  EXPECT_GT(lb.snap(Arm::LEFT).counters.stale_replies, 50u);
  bool reported = false;
  for (const StateEvent& e : lb.events(Arm::LEFT)) reported |= e.to == ChannelState::STALE && e.reason == StateReason::TARGET_STALE;
  EXPECT_TRUE(reported);
  // a fresh target resumes the motion
  ASSERT_TRUE(lb.follow(target, [&] { return lb.snap(Arm::LEFT).state == ChannelState::RUNNING &&
                                             std::abs(lb.snap(Arm::LEFT).commanded[0] - held_l) > 0.01; }, 5.0));
  expect_safe(lb);
}

TEST(StreamLoopback, TwentyPercentLossBothWays) {
  SimConfig sc = sim_defaults();
  sc.faults.loss = 0.2;
  sc.faults.reply_loss = 0.2;
  sc.seed = 11;
  Loopback lb(sc);
  const Theta target = step14();
  ASSERT_TRUE(lb.follow(target, [&] { return lb.converged(target, 1e-3); }, 15.0));
  for (Arm a : {Arm::LEFT, Arm::RIGHT}) {
    const SimArmStatus s = lb.sim_arm(a);
    const ChannelSnapshot c = lb.snap(a);
    EXPECT_GT(s.dropped, 10u);
    EXPECT_GT(s.reply_dropped, 10u);
    EXPECT_GT(s.missed_cycles, 10u);
    EXPECT_GT(c.counters.lost, 10u);
    EXPECT_EQ(c.counters.sessions, 1u);
    EXPECT_EQ(c.state, ChannelState::RUNNING);
  }
  expect_safe(lb);
}

TEST(StreamLoopback, DelaySpikesDuplicatesAndReordering) {
  SimConfig sc = sim_defaults();
  sc.faults.delay_probability = 0.05;
  sc.faults.delay = 0.02;
  sc.faults.duplicate = 0.1;
  sc.faults.reorder = 0.1;
  sc.seed = 12;
  Loopback lb(sc);
  const Theta target = step14();
  ASSERT_TRUE(lb.follow(target, [&] { return lb.converged(target, 1e-3); }, 15.0));
  for (Arm a : {Arm::LEFT, Arm::RIGHT}) {
    const SimArmStatus s = lb.sim_arm(a);
    const ChannelSnapshot c = lb.snap(a);
    EXPECT_GT(s.delayed, 5u);
    EXPECT_GT(s.duplicated, 5u);
    EXPECT_GT(s.reordered, 5u);
    EXPECT_GT(c.counters.superseded, 0u);  // the stalled messages arrive together
    EXPECT_GT(c.counters.duplicates + c.counters.reordered, 10u);
    EXPECT_EQ(c.counters.sessions, 1u);
    EXPECT_GT(c.interval_max, 0.015);
  }
  expect_safe(lb);
}

TEST(StreamLoopback, GarbageAndForeignDatagramsAreCountedAndIgnored) {
  SimConfig sc = sim_defaults();
  sc.faults.garbage = 0.1;
  sc.seed = 13;
  Loopback lb(sc);
  ASSERT_TRUE(wait_until([&] { return lb.snap(Arm::LEFT).in_session && lb.snap(Arm::RIGHT).in_session; }, 5.0));
  FakeController intruder;  // 127.0.0.1, but not the controller's port
  const Theta target = step14();
  int sent = 0;
  Joints7 elsewhere = yumi_home_pose(Arm::LEFT);
  elsewhere[0] += 1.0;
  const std::uint8_t junk[] = {0x12, 0x05, 0x0a, 0x03};
  ASSERT_TRUE(lb.follow(target, [&] {
    // a valid "restart" from the wrong port, and junk, to both arms
    for (Arm a : {Arm::LEFT, Arm::RIGHT}) {
      intruder.send(robot_message(0, elsewhere), lb.streamer.channel(a).port());
      intruder.send_bytes(junk, sizeof junk, lb.streamer.channel(a).port());
      sent += 2;
    }
    return lb.converged(target, 1e-3);
  }, 15.0));
  ASSERT_TRUE(wait_until([&] { return lb.snap(Arm::LEFT).counters.foreign + lb.snap(Arm::RIGHT).counters.foreign ==
                                      static_cast<std::uint64_t>(sent); }, 5.0));
  for (Arm a : {Arm::LEFT, Arm::RIGHT}) {
    const ChannelSnapshot c = lb.snap(a);
    EXPECT_GT(lb.sim_arm(a).garbage_sent, 10u);
    EXPECT_GT(c.counters.malformed + c.counters.unusable, 5u);
    EXPECT_LE(c.counters.malformed + c.counters.unusable, lb.sim_arm(a).garbage_sent);
    EXPECT_EQ(c.counters.sessions, 1u);
    EXPECT_EQ(c.state, ChannelState::RUNNING);
  }
  expect_safe(lb);
}

TEST(StreamLoopback, ControllerRestartMidSessionIsReportedAndRecovered) {
  Loopback lb(sim_defaults(), [](ChannelConfig& c) { c.session_timeout = 0.5; });
  const Theta target = step14();
  const Theta back = home14();
  // moving when the left controller restarts
  ASSERT_TRUE(lb.follow(target, [&] { return std::abs(lb.sim_arm(Arm::LEFT).joints[0] - back[0]) > 0.05; }, 5.0));
  lb.sim.restart(Arm::LEFT);
  ASSERT_TRUE(lb.follow(target, [&] { return lb.snap(Arm::LEFT).counters.restarts == 1; }, 5.0));
  ASSERT_TRUE(lb.follow(target, [&] { return lb.converged(target, 1e-3); }, 10.0));
  // a restart that takes longer than session_timeout: the session ends, a new one starts
  lb.sim.restart(Arm::RIGHT, 0.8);
  ASSERT_TRUE(lb.follow(back, [&] { return lb.snap(Arm::RIGHT).state == ChannelState::WAITING; }, 5.0));
  ASSERT_TRUE(lb.follow(back, [&] { return lb.converged(back, 1e-3); }, 15.0));
  auto has = [](const std::vector<StateEvent>& ev, StateReason r) {
    for (const StateEvent& e : ev)
      if (e.reason == r) return true;
    return false;
  };
  const auto left = lb.events(Arm::LEFT), right = lb.events(Arm::RIGHT);
  EXPECT_TRUE(has(left, StateReason::CONTROLLER_RESTART));
  EXPECT_TRUE(has(right, StateReason::CONTROLLER_SILENT));
  // (sessions could exceed 2 if the machine stalled longer than session_timeout; restarts are
  // told by the seqno alone)
  EXPECT_EQ(lb.snap(Arm::LEFT).counters.restarts, 1u);
  EXPECT_GE(lb.snap(Arm::LEFT).counters.sessions, 2u);
  EXPECT_GE(lb.snap(Arm::RIGHT).counters.sessions, 2u);
  EXPECT_EQ(lb.snap(Arm::RIGHT).counters.restarts, 0u);
  EXPECT_EQ(lb.sim_arm(Arm::LEFT).restarts, 1u);
  EXPECT_GE(lb.sim_arm(Arm::LEFT).sensor_sessions, 2u);
  expect_safe(lb);
}

TEST(StreamLoopback, EverythingAtOnce) {
  SimConfig sc = sim_defaults();
  sc.faults.loss = 0.2;
  sc.faults.reply_loss = 0.1;
  sc.faults.delay_probability = 0.03;
  sc.faults.duplicate = 0.05;
  sc.faults.reorder = 0.05;
  sc.faults.garbage = 0.05;
  sc.seed = 14;
  Loopback lb(sc);
  const Theta target = step14(-1.0);
  ASSERT_TRUE(lb.follow(target, [&] { return std::abs(lb.sim_arm(Arm::RIGHT).joints[0] - home14()[7]) > 0.05; }, 5.0));
  lb.sim.restart(Arm::RIGHT);
  lb.sim.restart(Arm::LEFT);
  ASSERT_TRUE(lb.follow(target, [&] { return lb.converged(target, 1e-3); }, 20.0));
  for (Arm a : {Arm::LEFT, Arm::RIGHT}) {
    EXPECT_EQ(lb.snap(a).state, ChannelState::RUNNING);
    EXPECT_GE(lb.snap(a).counters.sessions, 2u);
  }
  expect_safe(lb);
}

}  // namespace
}  // namespace pliant
