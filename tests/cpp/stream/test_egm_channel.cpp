// One channel driven by hand from the test thread (no socket thread): session start, one
// generator step per reply whatever the gap, drops by reason and the counters' sum, restarts and
// what is not one, session binding, controller states, feedback checks, the cycle-time check,
// latched errors, the wire layout of the reply.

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
using testing::fates;
using testing::Joints7;
using testing::loopback_config;
using testing::reference_of;
using testing::robot_message;

constexpr double kWireTol = 1e-12;  // rad -> deg -> rad
constexpr int kCheckCycles = 17;    // messages until the controller's cycle is measured (16 intervals)

struct Manual {
  explicit Manual(ChannelConfig cfg = {}, bool filter_port = true) : ctrl(), ch(configure(cfg, filter_port)) { ch.open(); }
  ChannelConfig configure(ChannelConfig cfg, bool filter_port) {
    ChannelConfig c = loopback_config(Arm::LEFT, filter_port ? ctrl.port() : 0);
    c.limits = cfg.limits;
    c.cycle_time = cfg.cycle_time;
    c.target_timeout = cfg.target_timeout;
    c.session_timeout = cfg.session_timeout;
    c.send_speed_ref = cfg.send_speed_ref;
    return c;
  }
  // send one EgmRobot, service once, return whether a reply came
  bool exchange(const egm::EgmRobot& msg, egm::EgmSensor* reply = nullptr, FakeController* from = nullptr) {
    (from ? *from : ctrl).send(msg, ch.port());
    ch.service(1.0);
    egm::EgmSensor r;
    const bool got = (from ? *from : ctrl).receive(r, 0.05);
    if (got && reply) *reply = r;
    return got;
  }
  // send one EgmRobot from `from` and service once, without waiting for a reply
  void push(const egm::EgmRobot& msg, FakeController& from) {
    from.send(msg, ch.port());
    ch.service(1.0);
  }
  bool exchange(std::uint32_t seqno, const Joints7& measured, egm::EgmSensor* reply = nullptr) {
    return exchange(robot_message(seqno, measured), reply);
  }
  // a session through its cycle-time check (the last of these replies is the first that may
  // move): returns the next seqno
  std::uint32_t establish(std::uint32_t first, const Joints7& measured) {
    for (int k = 0; k < kCheckCycles; ++k) EXPECT_TRUE(exchange(first + k, measured)) << "establishing, message " << k;
    EXPECT_TRUE(ch.snapshot().cycle_time_checked);
    return first + kCheckCycles;
  }
  std::vector<StateEvent> events() {
    StateEvent buf[64];
    const std::size_t n = ch.poll_events(buf, 64);
    return std::vector<StateEvent>(buf, buf + n);
  }
  ChannelSnapshot snap() const { return ch.snapshot(); }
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

// Judges consecutive references as the controller would: the step of each from the previous one
// over one cycle's allowed motion (velocity and acceleration limits per cycle).
struct StepJudge {
  // from a channel's last reference and its velocity
  explicit StepJudge(const EgmChannel& ch) : lim(ch.config().limits), dt(ch.config().cycle_time) {
    const ChannelSnapshot s = ch.snapshot();
    prev = s.commanded;
    for (int j = 0; j < 7; ++j) step[j] = s.commanded_velocity[j] * dt;
  }
  // the largest step ratio of q after the previous reference; q becomes the previous one
  double next(const Joints7& q) {
    double r = 0;
    for (int j = 0; j < 7; ++j) {
      const double s = q[j] - prev[j];
      r = std::max(r, std::abs(s) / (lim.max_velocity[j] * dt));
      r = std::max(r, std::abs(s - step[j]) / (lim.max_acceleration[j] * dt * dt));
      step[j] = s;
    }
    prev = q;
    return r;
  }
  MotionLimits lim;
  double dt;
  Joints7 prev{}, step{};
};

constexpr double kStepTol = 1.0 + 1e-6;  // rad -> deg -> rad rounding

bool has_event(const std::vector<StateEvent>& ev, ChannelState to, StateReason reason) {
  for (const StateEvent& e : ev)
    if (e.to == to && e.reason == reason) return true;
  return false;
}

void pace() { std::this_thread::sleep_for(std::chrono::milliseconds(3)); }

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
  const ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.state, ChannelState::HOLDING);
  EXPECT_TRUE(s.in_session && s.has_measured);
  EXPECT_EQ(s.session_source, (Endpoint{testing::kLoopback, m.ctrl.port()}));
  expect_near(s.measured, measured, kWireTol, "snapshot measured");
  const auto ev = m.events();
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].to, ChannelState::HOLDING);
  EXPECT_EQ(ev[0].reason, StateReason::SESSION_STARTED);
}

TEST(EgmChannel, NothingMovesUntilTheControllersCycleIsMeasured) {
  Manual m;
  m.ch.set_target(offset(home(), 0.5).data());
  egm::EgmSensor r;
  for (int k = 0; k < kCheckCycles - 1; ++k) {
    ASSERT_TRUE(m.exchange(k, home(), &r));
    expect_near(reference_of(r), home(), kWireTol, "while measuring the cycle");
    EXPECT_FALSE(m.snap().cycle_time_checked);
    EXPECT_EQ(m.snap().state, ChannelState::HOLDING);
  }
  // the 16th interval is measured when the 17th message arrives: its reply is the first step
  ASSERT_TRUE(m.exchange(kCheckCycles - 1, home(), &r));
  EXPECT_TRUE(m.snap().cycle_time_checked);
  EXPECT_DOUBLE_EQ(m.snap().measured_cycle_time, 0.004);  // from the controller's tm stamps
  EXPECT_EQ(m.snap().state, ChannelState::RUNNING);
  EXPECT_NE(reference_of(r)[0], home()[0]);
}

TEST(EgmChannel, EachReplyIsOneGeneratorStepWhateverTheSeqnoGap) {
  Manual m;
  const Joints7 start = home();
  const Joints7 target = offset(home(), 0.5);
  const MotionLimits& lim = m.ch.config().limits;
  const double dt = m.ch.config().cycle_time;
  m.ch.set_target(target.data());
  std::uint32_t seq = m.establish(100, start);  // a session may start at any seqno
  TrajectoryGenerator ref(lim, dt);
  ref.reset(start.data());
  ref.step_toward(target.data());  // the establishing exchange's last reply
  egm::EgmSensor r;
  StepJudge judge(m.ch);
  for (int j = 0; j < 7; ++j) EXPECT_EQ(judge.prev[j], ref.position()[j]);
  std::uint32_t reply_seq = kCheckCycles - 1, steps = kCheckCycles - 1, lost = 0;
  // 120 cycles = 480 ms of lost messages, just under the 0.5 s session timeout
  for (std::uint32_t gap : {1u, 1u, 3u, 1u, 50u, 1u, 120u, 1u, 1u, 2u, 1u}) {
    seq += gap - 1;
    lost += gap - 1;
    ref.step_toward(target.data());  // one step per reply, however many cycles passed
    ++steps;
    ASSERT_TRUE(m.exchange(seq++, start, &r));
    const Joints7 q = reference_of(r);
    Joints7 want;
    std::copy(ref.position(), ref.position() + 7, want.begin());
    expect_near(q, want, kWireTol, "stepped reply");
    EXPECT_LE(judge.next(q), kStepTol) << "after a gap of " << gap;
    EXPECT_EQ(r.header.seqno, ++reply_seq);
    EXPECT_EQ(r.header.tm, steps * 4) << "tm = the reference's trajectory time, ms";
  }
  const ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.state, ChannelState::RUNNING);
  EXPECT_EQ(s.counters.lost, lost);
  EXPECT_EQ(s.counters.steps, steps);
  EXPECT_EQ(s.counters.sessions, 1u);
  EXPECT_EQ(fates(s.counters), s.counters.datagrams);
}

TEST(EgmChannel, AStalledChannelAnswersThePileOnceWithOneStep) {
  Manual m;
  const Joints7 target = offset(home(), 0.5);
  m.ch.set_target(target.data());
  std::uint32_t seq = m.establish(0, home());
  egm::EgmSensor r;
  for (int k = 0; k < 40; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));  // cruising up
  StepJudge judge(m.ch);
  // the socket thread does not run for 25 controller cycles: they pile up in the kernel
  for (int k = 0; k < 25; ++k) m.ctrl.send(robot_message(seq++, home()), m.ch.port());
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  int replies = 0;
  for (int k = 0; k < 50 && m.snap().counters.datagrams < static_cast<std::uint64_t>(seq); ++k)
    replies += m.ch.service(0.05);
  EXPECT_EQ(replies, 1) << "all 25 arrived in one batch";
  int received = 0;
  while (m.ctrl.receive(r, 0.05)) ++received;
  ASSERT_EQ(received, 1);
  const Joints7 q = reference_of(r);
  EXPECT_LE(judge.next(q), kStepTol);
  const ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.counters.superseded, 24u);
  EXPECT_EQ(s.counters.lost, 0u);
  EXPECT_EQ(s.controller_seqno, seq - 1);
  EXPECT_EQ(fates(s.counters), s.counters.datagrams);
}

TEST(EgmChannel, DuplicatesReorderedAndLateAreDroppedAndCountedOnce) {
  Manual m;
  std::uint32_t seq = m.establish(10, home());
  ASSERT_TRUE(m.exchange(seq + 2, home()));      // seq, seq + 1 lost for now
  EXPECT_EQ(m.snap().counters.lost, 2u);
  EXPECT_FALSE(m.exchange(seq + 2, home()));     // duplicate
  EXPECT_FALSE(m.exchange(seq + 1, home()));     // reordered: arrives after all
  EXPECT_EQ(m.snap().counters.lost, 1u);
  EXPECT_FALSE(m.exchange(seq + 1, home()));     // and again: a duplicate now
  EXPECT_FALSE(m.exchange(seq - 5, home()));     // older than the reorder window: late
  ASSERT_TRUE(m.exchange(seq + 12, home()));     // 9 more lost
  EXPECT_FALSE(m.exchange(seq + 3, home()));     // 9 cycles late: late, and not lost after all
  ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.counters.duplicates, 2u);
  EXPECT_EQ(s.counters.reordered, 1u);
  EXPECT_EQ(s.counters.late, 2u);
  EXPECT_EQ(s.counters.lost, 1u + 8u);  // seq and seq + 4 .. seq + 11
  EXPECT_EQ(s.counters.sessions, 1u);
  EXPECT_EQ(s.counters.restarts, 0u);
  EXPECT_EQ(fates(s.counters), s.counters.datagrams);
}

TEST(EgmChannel, LateDatagramsAreNeverTakenForARestart) {
  ChannelConfig cfg;
  cfg.target_timeout = 10.0;  // the target is set once
  Manual m(cfg);
  const Joints7 target = offset(home(), 0.8);
  m.ch.set_target(target.data());
  std::uint32_t seq = m.establish(500, home());
  egm::EgmSensor r;
  for (int k = 0; k < 60; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));  // moving
  const Joints7 moving = reference_of(r);
  ASSERT_GT(std::abs(moving[0] - home()[0]), 1e-3);
  // one datagram 10 cycles (40 ms) late, then the next live one
  EXPECT_FALSE(m.exchange(seq - 10, home()));
  ASSERT_TRUE(m.exchange(seq++, home(), &r));
  // a cluster of consecutive late datagrams at the controller's cadence while the live ones due
  // meanwhile are late too: one short of restart_confirmation is never a restart
  const int k_confirm = m.ch.config().restart_confirmation;
  for (int k = 0; k + 1 < k_confirm; ++k) {
    EXPECT_FALSE(m.exchange(seq - 10 + k, home()));
    pace();
  }
  ASSERT_TRUE(m.exchange(seq++, home(), &r));
  // stale ones interleaved with the live sequence, each a candidate that the next live one refutes
  for (int k = 0; k < 10; ++k) {
    EXPECT_FALSE(m.exchange(seq - 12, home()));
    pace();
    ASSERT_TRUE(m.exchange(seq++, home(), &r));
  }
  const ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.counters.restarts, 0u);
  EXPECT_EQ(s.counters.sessions, 1u);
  EXPECT_EQ(s.state, ChannelState::RUNNING);
  EXPECT_EQ(s.counters.late, 1u + (k_confirm - 1) + 10u);
  EXPECT_EQ(s.counters.duplicates, 0u);
  EXPECT_NE(reference_of(r)[0], home()[0]) << "never snapped back to the stale position";
  EXPECT_TRUE(m.events().size() > 0);
  EXPECT_EQ(fates(s.counters), s.counters.datagrams);
}

TEST(EgmChannel, ABurstOfStaleDatagramsIsNoRestart) {
  // consecutive stale datagrams arriving at once: consistent, but not spread in time as a
  // controller sends them. A restart needs restart_confirmation messages spread over at least half
  // their cycles; a burst sent within a quarter of that must never be one. (A stalled test thread
  // could spread the sends further: then try again.)
  for (int attempt = 0; attempt < 20; ++attempt) {
    Manual m;
    const auto& config = m.ch.config();
    const auto burst_limit = std::chrono::duration<double>(0.25 * (config.restart_confirmation - 1) * config.cycle_time);
    std::uint32_t seq = m.establish(200, home());
    for (int k = 0; k < 40; ++k) ASSERT_TRUE(m.exchange(seq++, home()));
    const auto t0 = std::chrono::steady_clock::now();
    for (std::uint32_t k = 0; k < 8; ++k) m.ctrl.send(robot_message(seq - 30 + k, home()), m.ch.port());
    if (std::chrono::steady_clock::now() - t0 > burst_limit) continue;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    m.ch.service(0.1);
    EXPECT_TRUE(m.ctrl.silent());
    EXPECT_EQ(m.snap().counters.restarts, 0u);
    EXPECT_EQ(m.snap().counters.late, 8u);
    return;
  }
  ADD_FAILURE() << "in 20 attempts this machine never sent 8 datagrams within a quarter of the restart spread";
}

TEST(EgmChannel, ARestartNeedsConsecutiveMessagesOfTheNewSequence) {
  Manual m;
  m.ch.set_target(offset(home(), 0.5).data());
  std::uint32_t seq = m.establish(0, home());
  egm::EgmSensor r;
  for (int k = 0; k < 40; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));
  ASSERT_GT(std::abs(reference_of(r)[0] - home()[0]), 0.001);
  m.events();
  // the controller restarts: seqno 0, 1, 2, ... at its cycle, the arm somewhere else now
  const Joints7 elsewhere = offset(home(), 0.01);
  const std::uint32_t k_confirm = static_cast<std::uint32_t>(m.ch.config().restart_confirmation);
  for (std::uint32_t k = 0; k + 1 < k_confirm; ++k) {
    EXPECT_FALSE(m.exchange(k, elsewhere)) << "answered before the restart was confirmed, message " << k;
    pace();
  }
  ASSERT_TRUE(m.exchange(k_confirm - 1, elsewhere, &r));
  expect_near(reference_of(r), elsewhere, kWireTol, "reply after restart");
  EXPECT_EQ(r.header.seqno, 0u);
  EXPECT_EQ(r.header.tm, 0u);
  auto ev = m.events();
  EXPECT_TRUE(has_event(ev, ChannelState::HOLDING, StateReason::CONTROLLER_RESTART));
  EXPECT_EQ(m.snap().counters.restarts, 1u);
  EXPECT_EQ(m.snap().counters.late, k_confirm - 1) << "the restart's first messages, before it was confirmed";
  // the new sequence is followed (and its cycle measured again before anything moves)
  seq = k_confirm;
  for (int k = 0; k < kCheckCycles; ++k) ASSERT_TRUE(m.exchange(seq++, elsewhere, &r));
  ASSERT_TRUE(m.exchange(seq++, elsewhere, &r));
  EXPECT_EQ(m.snap().state, ChannelState::RUNNING);
  // a restart whose seqno 0 was lost: the seqno jumps far back; and one far forward
  for (std::uint32_t start : {3u, 1000000u}) {
    for (std::uint32_t k = 0; k < k_confirm; ++k) {
      const bool got = m.exchange(start + k, home(), &r);
      EXPECT_EQ(got, k + 1 == k_confirm) << "restart to " << start << ", message " << k;
      pace();
    }
    expect_near(reference_of(r), home(), kWireTol, "reply after the restart");
  }
  const ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.counters.restarts, 3u);
  EXPECT_EQ(s.counters.sessions, 4u);
  EXPECT_EQ(s.counters.jumped, k_confirm - 1);
  EXPECT_EQ(fates(s.counters), s.counters.datagrams);
}

TEST(EgmChannel, SilenceEndsTheSession) {
  ChannelConfig cfg;
  cfg.session_timeout = 0.3;  // far above a scheduling hiccup between the two exchanges
  Manual m(cfg);
  ASSERT_TRUE(m.exchange(0, home()));
  ASSERT_TRUE(m.exchange(1, home()));
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  m.ch.service(0.001);  // an idle wake-up notices
  EXPECT_EQ(m.snap().state, ChannelState::WAITING);
  egm::EgmSensor r;
  const Joints7 other = offset(home(), 0.02);
  ASSERT_TRUE(m.exchange(2, other, &r));
  expect_near(reference_of(r), other, kWireTol, "first reply of the next session");
  const auto ev = m.events();
  ASSERT_EQ(ev.size(), 3u);
  EXPECT_EQ(ev[1].reason, StateReason::CONTROLLER_SILENT);
  EXPECT_EQ(ev[2].reason, StateReason::SESSION_STARTED);
  EXPECT_EQ(m.snap().counters.restarts, 0u);
}

TEST(EgmChannel, ASessionIsBoundToTheSourcePortThatStartedIt) {
  Manual m(ChannelConfig{}, /*filter_port=*/false);  // any port of 127.0.0.1 may start a session
  FakeController stranger;                          // same address, another port
  const Joints7 target = offset(home(), 0.5);
  m.ch.set_target(target.data());
  std::uint32_t seq = m.establish(40, home());
  egm::EgmSensor r;
  for (int k = 0; k < 30; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));
  StepJudge judge(m.ch);
  const Joints7 elsewhere = offset(home(), 0.3);
  // the stranger sends seqno 0, the next seqno and 100 ahead, between the controller's messages
  for (int k = 0; k < 12; ++k) {
    const std::uint32_t sseq = k % 3 == 0 ? 0u : k % 3 == 1 ? seq : seq + 100;
    m.push(robot_message(sseq, elsewhere), stranger);
    ASSERT_TRUE(m.exchange(seq++, home(), &r));
    EXPECT_LE(judge.next(reference_of(r)), kStepTol);
  }
  EXPECT_TRUE(stranger.silent()) << "a reply to the stranger";
  const ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.counters.foreign, 12u);
  EXPECT_EQ(s.counters.restarts, 0u);
  EXPECT_EQ(s.counters.sessions, 1u);
  EXPECT_EQ(s.state, ChannelState::RUNNING) << "a few stray datagrams are not a second controller";
  EXPECT_EQ(s.session_source.port, m.ctrl.port());
  EXPECT_EQ(fates(s.counters), s.counters.datagrams);
}

TEST(EgmChannel, ASecondStreamOnThePortIsALatchedError) {
  Manual m(ChannelConfig{}, /*filter_port=*/false);
  FakeController other_arm;
  m.ch.set_target(offset(home(), 0.5).data());
  std::uint32_t seq = m.establish(0, home());
  egm::EgmSensor r;
  for (int k = 0; k < 50; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));  // moving
  // the other arm's controller, misconfigured onto this port, sends every cycle too
  std::uint32_t other_seq = 7000;
  int k = 0;
  for (; k < 100 && m.snap().state != ChannelState::ERROR; ++k) {
    m.push(robot_message(other_seq++, yumi_home_pose(Arm::RIGHT)), other_arm);
    m.exchange(seq++, home(), &r);
  }
  EXPECT_TRUE(other_arm.silent()) << "a reply to the other arm's controller";
  ChannelSnapshot s = m.snap();
  ASSERT_EQ(s.state, ChannelState::ERROR);
  EXPECT_EQ(s.reason, StateReason::TWO_CONTROLLERS);
  EXPECT_LT(k, 40) << "noticed within about 0.15 s of a 250 Hz second stream";
  EXPECT_EQ(s.other_source.port, other_arm.port());
  const std::string text = m.ch.describe_state();
  EXPECT_NE(text.find(s.session_source.to_string()), std::string::npos) << text;
  EXPECT_NE(text.find(s.other_source.to_string()), std::string::npos) << text;
  EXPECT_NE(text.find("Transmission Protocol"), std::string::npos) << text;
  // the session's controller still gets replies: braking to rest, then holding, targets ignored
  m.ch.set_target(offset(home(), -0.5).data());
  StepJudge judge(m.ch);
  int still = 0;
  for (int n = 0; n < 300 && still < 5; ++n) {
    ASSERT_TRUE(m.exchange(seq++, home(), &r));
    const Joints7 q = reference_of(r);
    still = q == judge.prev ? still + 1 : 0;
    EXPECT_LE(judge.next(q), kStepTol);
  }
  EXPECT_EQ(still, 5);
  EXPECT_EQ(m.snap().state, ChannelState::ERROR);
  EXPECT_TRUE(m.ch.at_rest() == false) << "a target is set";
  m.ch.clear_target();
  ASSERT_TRUE(m.exchange(seq++, home(), &r));
  EXPECT_TRUE(m.ch.at_rest());
  EXPECT_EQ(fates(m.snap().counters), m.snap().counters.datagrams);
}

TEST(EgmChannel, AMisroutedArmThatStartsTheSessionNeverMoves) {
  Manual m(ChannelConfig{}, /*filter_port=*/false);
  FakeController right_arm;  // misconfigured onto this port, and first to speak
  m.ch.set_target(offset(home(), 0.5).data());
  const Joints7 right_home = yumi_home_pose(Arm::RIGHT);
  egm::EgmSensor r;
  std::uint32_t seq = 0, left_seq = 500;
  for (int k = 0; k < 100 && m.snap().state != ChannelState::ERROR; ++k) {
    ASSERT_TRUE(m.exchange(robot_message(seq++, right_home), &r, &right_arm));
    expect_near(reference_of(r), right_home, kWireTol, "the misrouted arm moved");
    m.push(robot_message(left_seq++, home()), m.ctrl);
  }
  EXPECT_EQ(m.snap().state, ChannelState::ERROR);
  EXPECT_EQ(m.snap().reason, StateReason::TWO_CONTROLLERS);
  EXPECT_FALSE(m.snap().motion_ready);
  // one stray datagram from another port only delays the first move (it must arrive while the
  // session's sender is alive, within 40 ms: a stalled test thread tries again)
  for (int attempt = 0; attempt < 3; ++attempt) {
    Manual n(ChannelConfig{}, false);
    FakeController stray;
    n.ch.set_target(offset(home(), 0.5).data());
    ASSERT_TRUE(n.exchange(0, home()));
    n.push(robot_message(0, offset(home(), 0.2)), stray);
    if (n.snap().other_source.port != stray.port()) continue;
    int held = 1;  // replies holding the measured position before the first step
    for (std::uint32_t k = 1; k < 100; ++k) {
      ASSERT_TRUE(n.exchange(k, home(), &r));
      if (reference_of(r) != home()) break;
      ++held;
      if (k == 30) {
        EXPECT_NE(n.ch.describe_state().find("second controller"), std::string::npos);
      }
    }
    EXPECT_EQ(held, 64);
    EXPECT_EQ(n.snap().state, ChannelState::RUNNING);
    return;
  }
  ADD_FAILURE() << "the stray datagram never arrived within 40 ms of the session's";
}

TEST(EgmChannel, InterleavedSequencesFromOneSourceAreALatchedError) {
  Manual m;
  std::uint32_t seq = m.establish(0, home());
  std::uint32_t other = 90000;
  for (int k = 0; k < 100 && m.snap().state != ChannelState::ERROR; ++k) {
    m.exchange(seq++, home());
    m.push(robot_message(other++, home()), m.ctrl);
  }
  const ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.state, ChannelState::ERROR);
  EXPECT_EQ(s.reason, StateReason::TWO_CONTROLLERS);
  EXPECT_EQ(s.counters.restarts, 0u);
  EXPECT_NE(m.ch.describe_state().find("interleaved"), std::string::npos);
}

TEST(EgmChannel, ARestartStormIsALatchedError) {
  Manual m;
  std::uint32_t base = 1000;
  m.establish(base, home());
  int restarts = 0;
  const std::uint32_t k_confirm = static_cast<std::uint32_t>(m.ch.config().restart_confirmation);
  for (int n = 0; n < 6 && m.snap().state != ChannelState::ERROR; ++n) {
    base = (n % 2 == 0) ? 0u : 1000000u;  // back to 0, or far ahead: both new sequences
    for (std::uint32_t k = 0; k < k_confirm; ++k) {
      m.exchange(base + k, home());
      pace();
    }
    restarts = static_cast<int>(m.snap().counters.restarts);
    for (std::uint32_t k = k_confirm; k < k_confirm + 7; ++k) m.exchange(base + k, home());
  }
  const ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.state, ChannelState::ERROR);
  EXPECT_EQ(s.reason, StateReason::RESTART_STORM);
  EXPECT_EQ(restarts, 5);
  EXPECT_NE(m.ch.describe_state().find("restarted 5 times"), std::string::npos);
}

TEST(EgmChannel, ImpossibleFeedbackIsDroppedAndNeverEchoed) {
  Manual m;
  auto with_abb_axis = [](std::uint32_t seqno, const Joints7& q, int axis, double degrees) {
    egm::EgmRobot msg = robot_message(seqno, q);
    msg.feed_back.joints.joints.values[axis - 1] = degrees;
    return msg;
  };
  // at a session's start: not answered, no session
  EXPECT_FALSE(m.exchange(with_abb_axis(0, home(), 3, 1718.0)));
  EXPECT_FALSE(m.snap().in_session);
  EXPECT_EQ(m.snap().counters.implausible, 1u);
  m.ch.set_target(offset(home(), 0.3).data());
  std::uint32_t seq = m.establish(1, home());
  egm::EgmSensor r;
  for (int k = 0; k < 20; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));
  StepJudge judge(m.ch);
  // mid-session: axis 3 at 1718 deg (limit 80), a NaN, axis 1 20 deg away in one cycle (4 ms)
  const egm::EgmRobot bad[] = {with_abb_axis(seq, home(), 3, 1718.0),
                               with_abb_axis(seq + 2, home(), 2, std::nan("")),
                               with_abb_axis(seq + 4, home(), 1, home()[0] * kDegPerRad + 20.0)};
  for (const egm::EgmRobot& b : bad) {
    EXPECT_FALSE(m.exchange(b));
    ASSERT_TRUE(m.exchange(b.header.seqno + 1, home(), &r));
    const Joints7 q = reference_of(r);
    EXPECT_LE(judge.next(q), kStepTol);
    for (int j = 0; j < 7; ++j) EXPECT_LT(std::abs(q[j] - home()[j]), 0.35) << "echoed, joint " << j;
  }
  seq += 6;
  ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.counters.implausible, 3u);
  EXPECT_EQ(s.counters.unusable, 1u);
  EXPECT_EQ(s.state, ChannelState::RUNNING);
  expect_near(s.measured, home(), kWireTol, "measured is the last good feedback");
  // three impossible jumps in a row: the feedback cannot be trusted any more
  for (int k = 0; k < 3; ++k) EXPECT_FALSE(m.exchange(with_abb_axis(seq++, home(), 1, home()[0] * kDegPerRad - 30.0)));
  s = m.snap();
  EXPECT_EQ(s.state, ChannelState::ERROR);
  EXPECT_EQ(s.reason, StateReason::IMPLAUSIBLE_FEEDBACK);
  EXPECT_EQ(fates(s.counters), s.counters.datagrams);
}

TEST(EgmChannel, ControllerStatesGateMotionAndResumeAsANewSession) {
  Manual m;
  const Joints7 target = offset(home(), 0.8);
  m.ch.set_target(target.data());
  std::uint32_t seq = m.establish(0, home());
  egm::EgmSensor r;
  for (int k = 0; k < 60; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));
  ASSERT_EQ(m.snap().state, ChannelState::RUNNING);
  m.events();
  // the arm stops where the controller put it (short of the reference); the controller reports
  // each state in turn
  const Joints7 still = offset(home(), 0.01);
  struct Gate {
    egm::MotorState motors;
    egm::MciState mci;
    egm::RapidExecState rapid;
    StateReason reason;
  };
  const Gate gates[] = {
      {egm::MotorState::MOTORS_ON, egm::MciState::MCI_STOPPED, egm::RapidExecState::RAPID_STOPPED, StateReason::RAPID_STOPPED},
      {egm::MotorState::MOTORS_ON, egm::MciState::MCI_STOPPED, egm::RapidExecState::RAPID_RUNNING, StateReason::EGM_NOT_RUNNING},
      {egm::MotorState::MOTORS_ON, egm::MciState::MCI_ERROR, egm::RapidExecState::RAPID_UNDEFINED, StateReason::EGM_NOT_RUNNING},
      {egm::MotorState::MOTORS_OFF, egm::MciState::MCI_RUNNING, egm::RapidExecState::RAPID_RUNNING, StateReason::MOTORS_OFF},
  };
  bool first = true;
  for (const Gate& g : gates) {
    for (int k = 0; k < 20; ++k) {
      egm::EgmRobot msg = robot_message(seq++, still);
      msg.motor_state.state = g.motors;
      msg.mci_state.state = g.mci;
      msg.rapid_exec_state.state = g.rapid;
      ASSERT_TRUE(m.exchange(msg, &r));
      // (the first such message alone does not suspend: one corrupt datagram must not)
      if (first && k == 0) continue;
      expect_near(reference_of(r), still, kWireTol, "holding the measured position");
    }
    first = false;
    EXPECT_EQ(m.snap().state, ChannelState::SUSPENDED);
    EXPECT_EQ(m.snap().reason, g.reason);
  }
  EXPECT_EQ(m.snap().counters.suspended_replies, 79u);
  // EGM runs again (two messages say so): a new session from the measured position
  ASSERT_TRUE(m.exchange(seq++, still, &r));
  EXPECT_EQ(m.snap().state, ChannelState::SUSPENDED);
  ASSERT_TRUE(m.exchange(seq++, still, &r));
  expect_near(reference_of(r), still, kWireTol, "first reply after resuming");
  EXPECT_EQ(r.header.seqno, 0u);
  const auto ev = m.events();
  EXPECT_TRUE(has_event(ev, ChannelState::SUSPENDED, StateReason::RAPID_STOPPED));
  EXPECT_TRUE(has_event(ev, ChannelState::HOLDING, StateReason::SESSION_STARTED));
  StepJudge judge(m.ch);  // from the measured position, at rest
  for (int k = 0; k < 20; ++k) {
    ASSERT_TRUE(m.exchange(seq++, still, &r));
    EXPECT_LE(judge.next(reference_of(r)), kStepTol);
  }
  EXPECT_EQ(m.snap().state, ChannelState::RUNNING);
  EXPECT_EQ(m.snap().counters.sessions, 2u);
  EXPECT_EQ(m.snap().counters.restarts, 0u);
  // a controller that does not report its states never moves
  Manual quiet;
  quiet.ch.set_target(target.data());
  for (std::uint32_t k = 0; k < 30; ++k) {
    egm::EgmRobot msg = robot_message(k, home());
    msg.has_mci_state = false;
    ASSERT_TRUE(quiet.exchange(msg, &r));
    expect_near(reference_of(r), home(), kWireTol, "no MCI state");
  }
  EXPECT_EQ(quiet.snap().reason, StateReason::EGM_NOT_RUNNING);
}

TEST(EgmChannel, OneCorruptStateReportNeitherSuspendsNorResumes) {
  Manual m;
  const Joints7 target = offset(home(), 0.8);
  m.ch.set_target(target.data());
  std::uint32_t seq = m.establish(0, home());
  egm::EgmSensor r;
  for (int k = 0; k < 30; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));
  const std::uint64_t sessions = m.snap().counters.sessions;
  StepJudge judge(m.ch);
  // an EgmRobot cut short after its feedback (no motor/MCI/RAPID states), between good ones
  for (int k = 0; k < 10; ++k) {
    egm::EgmRobot cut = robot_message(seq++, home());
    if (k % 3 == 1) cut.has_motor_state = cut.has_mci_state = cut.has_rapid_exec_state = false;
    ASSERT_TRUE(m.exchange(cut, &r));
    EXPECT_LE(judge.next(reference_of(r)), kStepTol);
    EXPECT_EQ(m.snap().state, ChannelState::RUNNING);
  }
  EXPECT_EQ(m.snap().counters.sessions, sessions);
  EXPECT_EQ(m.snap().counters.suspended_replies, 0u);
}

TEST(EgmChannel, ACycleTimeMismatchRefusesToMove) {
  ChannelConfig cfg;
  cfg.cycle_time = 0.04;  // the controller runs at 4 ms (tm = 4 ms per seqno)
  Manual m(cfg);
  m.ch.set_target(offset(home(), 0.5).data());
  egm::EgmSensor r;
  for (std::uint32_t k = 0; k < 40; ++k) {
    ASSERT_TRUE(m.exchange(k, home(), &r));
    expect_near(reference_of(r), home(), kWireTol, "nothing moves");
  }
  const ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.state, ChannelState::ERROR);
  EXPECT_EQ(s.reason, StateReason::CYCLE_TIME_MISMATCH);
  EXPECT_DOUBLE_EQ(s.measured_cycle_time, 0.004);
  const std::string text = m.ch.describe_state();
  EXPECT_NE(text.find("every 4 ms"), std::string::npos) << text;
  EXPECT_NE(text.find("cycle_time is 40 ms"), std::string::npos) << text;
  // without the controller's stamps, kernel receive times measure the cycle: messages sent back
  // to back are not a 4 ms controller either
  Manual fast;
  for (std::uint32_t k = 0; k < 40; ++k) {
    egm::EgmRobot msg = robot_message(k, home());
    msg.header.has_tm = false;
    fast.exchange(msg);
  }
  EXPECT_EQ(fast.snap().reason, StateReason::CYCLE_TIME_MISMATCH);
  EXPECT_LT(fast.snap().measured_cycle_time, 0.003);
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
  ChannelSnapshot s = m.snap();
  EXPECT_EQ(s.counters.foreign, 1u);
  EXPECT_EQ(s.counters.malformed, 2u);
  EXPECT_FALSE(s.in_session);
  egm::EgmSensor r;
  ASSERT_TRUE(m.exchange(0, home(), &r));
  expect_near(reference_of(r), home(), kWireTol, "the real controller");
  EXPECT_EQ(m.snap().counters.sessions, 1u);
  EXPECT_EQ(fates(m.snap().counters), m.snap().counters.datagrams);
}

TEST(EgmChannel, FeedbackWithoutTheSeventhAxisIsAnError) {
  Manual m;
  egm::EgmRobot six_axis = robot_message(0, home());
  six_axis.feed_back.has_external_joints = false;
  six_axis.feed_back.external_joints.joints.count = 0;
  m.ctrl.send(six_axis, m.ch.port());
  m.ch.service(1.0);
  EXPECT_TRUE(m.ctrl.silent());
  EXPECT_EQ(m.snap().state, ChannelState::ERROR);
  EXPECT_EQ(m.snap().counters.unusable, 1u);
  // mid-session, one odd message is dropped without ending the session
  ASSERT_TRUE(m.exchange(1, home()));
  egm::EgmRobot no_header = robot_message(2, home());
  no_header.has_header = false;
  m.ctrl.send(no_header, m.ch.port());
  m.ch.service(1.0);
  EXPECT_TRUE(m.ctrl.silent());
  EXPECT_EQ(m.snap().state, ChannelState::HOLDING);
  ASSERT_TRUE(m.exchange(2, home()));
  for (std::uint32_t k = 3; k < 6; ++k) {
    egm::EgmRobot nan_feedback = robot_message(k, home());
    nan_feedback.feed_back.joints.joints.values[1] = std::nan("");
    m.ctrl.send(nan_feedback, m.ch.port());
    m.ch.service(1.0);
  }
  EXPECT_EQ(m.snap().state, ChannelState::ERROR);  // three in a row
  EXPECT_EQ(m.snap().reason, StateReason::BAD_FEEDBACK);
  const auto ev = m.events();
  EXPECT_EQ(ev.front().reason, StateReason::BAD_FEEDBACK);
  EXPECT_EQ(m.snap().counters.unusable, 5u);
  EXPECT_EQ(m.snap().counters.lost, 0u) << "received, unusable: not lost";
  EXPECT_NE(m.ch.describe_state().find("externalJoints"), std::string::npos);
  EXPECT_EQ(fates(m.snap().counters), m.snap().counters.datagrams);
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
  EXPECT_FALSE(m.snap().has_target);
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
  const ChannelSnapshot s = m.snap();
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
  std::uint32_t seq = m.establish(0, home());
  egm::EgmSensor r;
  for (int k = 0; k < 30; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));
  EXPECT_EQ(m.snap().state, ChannelState::RUNNING);
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  Joints7 prev = reference_of(r), prev_v{};
  for (int j = 0; j < 7; ++j) prev_v[j] = m.snap().commanded_velocity[j];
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
  EXPECT_EQ(m.snap().state, ChannelState::STALE);
  EXPECT_GT(m.snap().counters.stale_replies, 10u);
  // a fresh target resumes
  m.ch.set_target(offset(home(), 1.0).data());
  ASSERT_TRUE(m.exchange(seq++, home(), &r));
  EXPECT_EQ(m.snap().state, ChannelState::RUNNING);
  m.ch.clear_target();
  ASSERT_TRUE(m.exchange(seq++, home(), &r));
  EXPECT_EQ(m.snap().state, ChannelState::HOLDING);
}

TEST(EgmChannel, SpeedReferenceIsTheGeneratorVelocityInDegreesPerSecond) {
  ChannelConfig cfg;
  cfg.send_speed_ref = true;
  Manual m(cfg);
  m.ch.set_target(offset(home(), 0.5).data());
  egm::EgmSensor r;
  std::uint32_t seq = m.establish(0, home());
  for (int k = 0; k < 20; ++k) ASSERT_TRUE(m.exchange(seq++, home(), &r));
  ASSERT_TRUE(r.has_speed_ref && r.speed_ref.has_joints && r.speed_ref.has_external_joints);
  Joints7 v;
  egm_to_chain(r.speed_ref.joints.joints.values, r.speed_ref.external_joints.joints.values[0], v.data());
  const ChannelSnapshot s = m.snap();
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
  c = loopback_config(Arm::LEFT);
  c.limits.max_acceleration[4] = 1e9;  // far beyond what a YuMi joint can do
  try {
    EgmChannel{c};
    FAIL() << "accepted max_acceleration = 1e9";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("max_acceleration of chain joint 5"), std::string::npos) << e.what();
  }
  c = loopback_config(Arm::LEFT);
  c.restart_confirmation = 1;  // one datagram must never be a restart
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
