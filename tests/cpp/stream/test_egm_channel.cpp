// One channel driven by hand from the test thread (no socket thread, no timing): session start,
// per-cycle stepping, drops by reason, restarts, the wire layout of the reply.

#include "stream/stream_test_utils.hpp"

#include <pliant/stream/egm_channel.hpp>
#include <pliant/stream/egm_streamer.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <thread>
#include <vector>

namespace pliant {
namespace {

using testing::FakeController;
using testing::Joints7;
using testing::loopback_config;
using testing::reference_of;
using testing::robot_message;

constexpr double kWireTol = 1e-12;  // rad -> deg -> rad

struct Manual {
  explicit Manual(ChannelConfig cfg = {}, bool filter_port = true) : ctrl(), ch(configure(cfg, filter_port)) { ch.open(); }
  ChannelConfig configure(ChannelConfig cfg, bool filter_port) {
    ChannelConfig c = loopback_config(Arm::LEFT, filter_port ? ctrl.port() : 0);
    c.limits = cfg.limits;
    c.target_timeout = cfg.target_timeout;
    c.session_timeout = cfg.session_timeout;
    c.send_speed_ref = cfg.send_speed_ref;
    return c;
  }
  // send one EgmRobot, service once, return whether a reply came
  bool exchange(std::uint32_t seqno, const Joints7& measured, egm::EgmSensor* reply = nullptr) {
    ctrl.send(robot_message(seqno, measured), ch.port());
    ch.service(1.0);
    egm::EgmSensor r;
    const bool got = ctrl.receive(r, 0.05);
    if (got && reply) *reply = r;
    return got;
  }
  std::vector<StateEvent> events() {
    StateEvent buf[64];
    const std::size_t n = ch.poll_events(buf, 64);
    return std::vector<StateEvent>(buf, buf + n);
  }
  FakeController ctrl;
  EgmChannel ch;
};

Joints7 home() { return yumi_home_pose(Arm::LEFT); }

Joints7 offset(Joints7 q, double d) {
  for (int j = 0; j < 7; ++j) q[j] += d * (j % 2 ? 1 : -1);  // away from home, inside the limits
  return q;
}

void expect_near(const Joints7& a, const Joints7& b, double tol, const char* what) {
  for (int j = 0; j < 7; ++j) EXPECT_NEAR(a[j], b[j], tol) << what << ", chain joint " << j + 1;
}

TEST(EgmChannel, FirstReplyHoldsMeasuredAndHasTheWireLayout) {
  Manual m;
  const Joints7 measured = offset(home(), 0.1);
  ASSERT_TRUE(m.ch.set_target(offset(home(), 0.3).data()) == 0);  // a target is already there
  egm::EgmSensor r;
  ASSERT_TRUE(m.exchange(0, measured, &r));
  expect_near(reference_of(r), measured, kWireTol, "first reply");
  EXPECT_TRUE(r.has_header && r.header.has_seqno && r.header.has_tm && r.header.has_mtype);
  EXPECT_EQ(r.header.seqno, 0u);
  EXPECT_EQ(r.header.tm, 0u);
  EXPECT_EQ(r.header.mtype, egm::MessageType::MSGTYPE_CORRECTION);
  EXPECT_EQ(r.planned.joints.joints.count, 6);
  EXPECT_EQ(r.planned.external_joints.joints.count, 1);
  EXPECT_FALSE(r.has_speed_ref);
  // axis 7 (chain 3) travels in externalJoints[0], in degrees
  EXPECT_NEAR(r.planned.external_joints.joints.values[0], measured[2] * kDegPerRad, 1e-9);
  EXPECT_NEAR(r.planned.joints.joints.values[2], measured[3] * kDegPerRad, 1e-9);  // ABB axis 3
  const ChannelSnapshot s = m.ch.snapshot();
  EXPECT_EQ(s.state, ChannelState::HOLDING);
  EXPECT_TRUE(s.in_session && s.has_measured);
  expect_near(s.measured, measured, kWireTol, "snapshot measured");
  const auto ev = m.events();
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].to, ChannelState::HOLDING);
  EXPECT_EQ(ev[0].reason, StateReason::SESSION_STARTED);
}

TEST(EgmChannel, EachControllerCycleIsOneGeneratorStep) {
  Manual m;
  const Joints7 start = home();
  const Joints7 target = offset(home(), 0.5);
  TrajectoryGenerator ref(m.ch.config().limits, m.ch.config().cycle_time);
  ref.reset(start.data());
  m.ch.set_target(target.data());
  egm::EgmSensor r;
  ASSERT_TRUE(m.exchange(100, start, &r));  // the session may start at any seqno
  std::uint32_t seq = 100, reply_seq = 0, cycles = 0;
  for (std::uint32_t gap : {1u, 1u, 3u, 1u, 2u, 1u, 1u, 1u}) {
    seq += gap;
    cycles += gap;
    for (std::uint32_t k = 0; k < gap; ++k) ref.step_toward(target.data());
    ASSERT_TRUE(m.exchange(seq, start, &r));
    Joints7 want;
    std::copy(ref.position(), ref.position() + 7, want.begin());
    expect_near(reference_of(r), want, kWireTol, "stepped reply");
    EXPECT_EQ(r.header.seqno, ++reply_seq);
    EXPECT_EQ(r.header.tm, cycles * 4) << "tm = controller time of the reference, ms";
  }
  const ChannelSnapshot s = m.ch.snapshot();
  EXPECT_EQ(s.state, ChannelState::RUNNING);
  EXPECT_EQ(s.counters.lost, 2u + 1u);  // the gaps of 3 and 2
  EXPECT_EQ(s.counters.cycles, cycles);
  EXPECT_EQ(s.counters.replies, 9u);
}

TEST(EgmChannel, DuplicatesAndLateMessagesAreNotAnswered) {
  Manual m;
  ASSERT_TRUE(m.exchange(10, home()));
  ASSERT_TRUE(m.exchange(11, home()));
  EXPECT_FALSE(m.exchange(11, home()));  // duplicate
  EXPECT_FALSE(m.exchange(9, home()));   // late, within the reorder window
  ASSERT_TRUE(m.exchange(12, home()));
  const ChannelSnapshot s = m.ch.snapshot();
  EXPECT_EQ(s.counters.duplicates, 1u);
  EXPECT_EQ(s.counters.reordered, 1u);
  EXPECT_EQ(s.counters.sessions, 1u);
  EXPECT_EQ(s.counters.replies, 3u);
}

TEST(EgmChannel, ABatchIsAnsweredOnceForItsLatestCycle) {
  Manual m;
  const Joints7 target = offset(home(), 0.5);
  m.ch.set_target(target.data());
  ASSERT_TRUE(m.exchange(0, home()));
  // three cycles queued before the channel wakes up, plus a duplicate and a late one
  for (std::uint32_t s : {1u, 2u, 3u, 3u, 2u}) m.ctrl.send(robot_message(s, home()), m.ch.port());
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  int replies = 0;
  for (int k = 0; k < 50 && m.ch.snapshot().counters.datagrams < 6; ++k) replies += m.ch.service(0.05);
  egm::EgmSensor r, last;
  int received = 0;
  while (m.ctrl.receive(r, 0.05)) last = r, ++received;
  const ChannelSnapshot s = m.ch.snapshot();
  // however the kernel batched them: each cycle is answered at most once, the last answer is
  // for cycle 3 (3 generator steps since the session start), nothing is counted twice
  EXPECT_EQ(received, replies);
  EXPECT_GE(received, 1);
  EXPECT_EQ(s.controller_seqno, 3u);
  EXPECT_EQ(last.header.tm, 12u);
  EXPECT_EQ(s.counters.cycles, 3u);
  EXPECT_EQ(s.counters.lost, 0u);
  EXPECT_EQ(s.counters.replies + s.counters.superseded + s.counters.duplicates + s.counters.reordered,
            s.counters.datagrams);
  EXPECT_EQ(s.counters.duplicates + s.counters.reordered, 2u);
}

TEST(EgmChannel, ControllerRestartStartsANewSessionHoldingMeasured) {
  Manual m;
  m.ch.set_target(offset(home(), 0.5).data());
  for (std::uint32_t s = 0; s < 50; ++s) ASSERT_TRUE(m.exchange(s, home()));
  egm::EgmSensor r;
  ASSERT_TRUE(m.exchange(50, home(), &r));
  const Joints7 moved = reference_of(r);
  ASSERT_GT(std::abs(moved[0] - home()[0]), 0.01);
  m.events();
  // the controller restarts: seqno 0, and the arm is somewhere else now
  const Joints7 elsewhere = offset(home(), 0.05);
  ASSERT_TRUE(m.exchange(0, elsewhere, &r));
  expect_near(reference_of(r), elsewhere, kWireTol, "reply after restart");
  EXPECT_EQ(r.header.seqno, 0u);
  EXPECT_EQ(r.header.tm, 0u);
  auto ev = m.events();
  ASSERT_GE(ev.size(), 1u);
  EXPECT_EQ(ev[0].reason, StateReason::CONTROLLER_RESTART);
  EXPECT_EQ(ev[0].to, ChannelState::HOLDING);
  // a restart whose seqno 0 was lost: the seqno jumps far back
  for (std::uint32_t s = 1; s < 40; ++s) ASSERT_TRUE(m.exchange(s, elsewhere));
  ASSERT_TRUE(m.exchange(3, home(), &r));
  expect_near(reference_of(r), home(), kWireTol, "reply after a backward jump");
  // and one that jumps far forward (more than session_timeout of cycles)
  ASSERT_TRUE(m.exchange(3 + 1000, elsewhere, &r));
  expect_near(reference_of(r), elsewhere, kWireTol, "reply after a forward jump");
  const ChannelSnapshot s = m.ch.snapshot();
  EXPECT_EQ(s.counters.sessions, 4u);
  EXPECT_EQ(s.counters.restarts, 3u);
}

TEST(EgmChannel, SilenceEndsTheSession) {
  ChannelConfig cfg;
  cfg.session_timeout = 0.3;  // far above a scheduling hiccup between the two exchanges
  Manual m(cfg);
  ASSERT_TRUE(m.exchange(0, home()));
  ASSERT_TRUE(m.exchange(1, home()));
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  m.ch.service(0.001);  // an idle wake-up notices
  EXPECT_EQ(m.ch.snapshot().state, ChannelState::WAITING);
  egm::EgmSensor r;
  const Joints7 other = offset(home(), 0.02);
  ASSERT_TRUE(m.exchange(2, other, &r));
  expect_near(reference_of(r), other, kWireTol, "first reply of the next session");
  const auto ev = m.events();
  ASSERT_EQ(ev.size(), 3u);
  EXPECT_EQ(ev[1].reason, StateReason::CONTROLLER_SILENT);
  EXPECT_EQ(ev[2].reason, StateReason::SESSION_STARTED);
  EXPECT_EQ(m.ch.snapshot().counters.restarts, 0u);
}

TEST(EgmChannel, ForeignMalformedAndOversizedDatagramsAreDropped) {
  Manual m;
  FakeController intruder;  // same address, another port
  intruder.send(robot_message(0, offset(home(), 0.3)), m.ch.port());
  m.ch.service(0.2);
  EXPECT_TRUE(m.ctrl.silent());
  EXPECT_TRUE(intruder.silent());
  const std::uint8_t garbage[] = {0xff, 0xff, 0xff, 0x07, 0x0a, 0x50};
  m.ctrl.send_bytes(garbage, sizeof garbage, m.ch.port());
  m.ch.service(0.2);
  std::vector<std::uint8_t> big(5000, 0x09);
  m.ctrl.send_bytes(big.data(), big.size(), m.ch.port());
  m.ch.service(0.2);
  EXPECT_TRUE(m.ctrl.silent());
  ChannelSnapshot s = m.ch.snapshot();
  EXPECT_EQ(s.counters.foreign, 1u);
  EXPECT_EQ(s.counters.malformed, 2u);
  EXPECT_FALSE(s.in_session);
  egm::EgmSensor r;
  ASSERT_TRUE(m.exchange(0, home(), &r));
  expect_near(reference_of(r), home(), kWireTol, "the real controller");
  EXPECT_EQ(m.ch.snapshot().counters.sessions, 1u);
}

TEST(EgmChannel, FeedbackWithoutTheSeventhAxisIsAnError) {
  Manual m;
  egm::EgmRobot six_axis = robot_message(0, home());
  six_axis.feed_back.has_external_joints = false;
  six_axis.feed_back.external_joints.joints.count = 0;
  m.ctrl.send(six_axis, m.ch.port());
  m.ch.service(1.0);
  EXPECT_TRUE(m.ctrl.silent());
  EXPECT_EQ(m.ch.snapshot().state, ChannelState::ERROR);
  EXPECT_EQ(m.ch.snapshot().counters.unusable, 1u);
  // mid-session, one odd message is dropped without ending the session
  ASSERT_TRUE(m.exchange(1, home()));
  egm::EgmRobot no_header = robot_message(2, home());
  no_header.has_header = false;
  m.ctrl.send(no_header, m.ch.port());
  m.ch.service(1.0);
  EXPECT_TRUE(m.ctrl.silent());
  EXPECT_EQ(m.ch.snapshot().state, ChannelState::HOLDING);
  ASSERT_TRUE(m.exchange(2, home()));
  egm::EgmRobot nan_feedback = robot_message(3, home());
  nan_feedback.feed_back.joints.joints.values[1] = std::nan("");
  for (int k = 0; k < 3; ++k) {
    m.ctrl.send(nan_feedback, m.ch.port());
    m.ch.service(1.0);
  }
  EXPECT_EQ(m.ch.snapshot().state, ChannelState::ERROR);  // three in a row
  const auto ev = m.events();
  EXPECT_EQ(ev.front().reason, StateReason::BAD_FEEDBACK);
  EXPECT_EQ(m.ch.snapshot().counters.unusable, 5u);
}

TEST(EgmChannel, NonFiniteTargetsAreRejectedAndNeverSent) {
  Manual m;
  Joints7 bad = home();
  bad[4] = std::nan("");
  EXPECT_THROW(m.ch.set_target(bad.data()), std::invalid_argument);
  bad[4] = INFINITY;
  EXPECT_THROW(m.ch.set_target(bad.data()), std::invalid_argument);
  ASSERT_TRUE(m.exchange(0, home()));
  egm::EgmSensor r;
  ASSERT_TRUE(m.exchange(1, home(), &r));
  expect_near(reference_of(r), home(), kWireTol, "nothing moved");
  EXPECT_FALSE(m.ch.snapshot().has_target);
  // the streamer checks all 14 values before setting either arm
  StreamerConfig sc;
  sc.left = loopback_config(Arm::LEFT);
  sc.right = loopback_config(Arm::RIGHT);
  EgmStreamer st(sc);
  double theta[14];
  for (int i = 0; i < 14; ++i) theta[i] = 0.0;
  theta[13] = -INFINITY;
  EXPECT_THROW(st.set_target(theta), std::invalid_argument);
}

TEST(EgmChannel, TargetsAreClampedToTheLimits) {
  Manual m;
  const MotionLimits& lim = m.ch.config().limits;
  Joints7 beyond;
  for (int j = 0; j < 7; ++j) beyond[j] = (j % 2 ? lim.lower[j] - 1.0 : lim.upper[j] + 1.0);
  EXPECT_EQ(m.ch.set_target(beyond.data()), 7);
  ASSERT_TRUE(m.exchange(0, home()));
  ASSERT_TRUE(m.exchange(1, home()));
  const ChannelSnapshot s = m.ch.snapshot();
  for (int j = 0; j < 7; ++j) EXPECT_EQ(s.target[j], j % 2 ? lim.lower[j] : lim.upper[j]);
  EXPECT_EQ(m.ch.targets_clamped(), 7u);
}

TEST(EgmChannel, StaleTargetStopsSmoothlyAndHolds) {
  ChannelConfig cfg;
  cfg.target_timeout = 0.3;
  Manual m(cfg);
  const MotionLimits& lim = m.ch.config().limits;
  const double dt = m.ch.config().cycle_time;
  m.ch.set_target(offset(home(), 1.0).data());
  std::uint32_t seq = 0;
  ASSERT_TRUE(m.exchange(seq++, home()));
  egm::EgmSensor r;
  for (int k = 0; k < 30; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));
  EXPECT_EQ(m.ch.snapshot().state, ChannelState::RUNNING);
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  Joints7 prev = reference_of(r), prev_v{};
  for (int j = 0; j < 7; ++j) prev_v[j] = m.ch.snapshot().commanded_velocity[j];
  int still = 0;
  for (int k = 0; k < 200 && still < 10; ++k) {
    ASSERT_TRUE(m.exchange(seq++, home(), &r));
    const Joints7 q = reference_of(r);
    bool moved = false;
    for (int j = 0; j < 7; ++j) {
      const double v = (q[j] - prev[j]) / dt;
      EXPECT_LE(std::abs(v - prev_v[j]), lim.max_acceleration[j] * dt * (1 + 1e-6) + 1e-9) << "joint " << j;
      EXPECT_LE(std::abs(v), std::abs(prev_v[j]) + 1e-9) << "a stop only slows down";
      moved = moved || q[j] != prev[j];
      prev_v[j] = v;
    }
    still = moved ? 0 : still + 1;
    prev = q;
  }
  EXPECT_EQ(still, 10);
  EXPECT_EQ(m.ch.snapshot().state, ChannelState::STALE);
  EXPECT_GT(m.ch.snapshot().counters.stale_replies, 10u);
  // a fresh target resumes
  m.ch.set_target(offset(home(), 1.0).data());
  ASSERT_TRUE(m.exchange(seq++, home(), &r));
  EXPECT_EQ(m.ch.snapshot().state, ChannelState::RUNNING);
  m.ch.clear_target();
  ASSERT_TRUE(m.exchange(seq++, home(), &r));
  EXPECT_EQ(m.ch.snapshot().state, ChannelState::HOLDING);
}

TEST(EgmChannel, SpeedReferenceIsTheGeneratorVelocityInDegreesPerSecond) {
  ChannelConfig cfg;
  cfg.send_speed_ref = true;
  Manual m(cfg);
  m.ch.set_target(offset(home(), 0.5).data());
  egm::EgmSensor r;
  ASSERT_TRUE(m.exchange(0, home(), &r));
  for (std::uint32_t s = 1; s < 20; ++s) ASSERT_TRUE(m.exchange(s, home(), &r));
  ASSERT_TRUE(r.has_speed_ref && r.speed_ref.has_joints && r.speed_ref.has_external_joints);
  Joints7 v;
  egm_to_chain(r.speed_ref.joints.joints.values, r.speed_ref.external_joints.joints.values[0], v.data());
  const ChannelSnapshot s = m.ch.snapshot();
  expect_near(v, s.commanded_velocity, 1e-12, "speedRef");
  EXPECT_GT(std::abs(v[0]), 0.1);
}

TEST(EgmChannel, ConfigurationIsValidated) {
  ChannelConfig c = loopback_config(Arm::LEFT);
  c.bind_address = "localhost";  // no DNS in the real-time component
  EXPECT_THROW(EgmChannel{c}, std::invalid_argument);
  c = loopback_config(Arm::LEFT);
  c.controller_address = "300.1.2.3";
  EXPECT_THROW(EgmChannel{c}, std::invalid_argument);
  c = loopback_config(Arm::LEFT);
  c.target_timeout = 0;
  EXPECT_THROW(EgmChannel{c}, std::invalid_argument);
  c = loopback_config(Arm::LEFT);
  c.limits.max_velocity[0] = 100;
  EXPECT_THROW(EgmChannel{c}, std::invalid_argument);
  // a taken port is a runtime error naming it
  EgmChannel a(loopback_config(Arm::LEFT));
  a.open();
  c = loopback_config(Arm::LEFT);
  c.port = a.port();
  EgmChannel b(c);
  try {
    b.open();
    FAIL() << "bound a taken port";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(std::to_string(a.port())), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace pliant
