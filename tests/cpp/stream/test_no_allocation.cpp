// No heap allocation in the per-packet path: decode -> generate -> encode -> send, with every
// branch of it exercised (drops of each kind, restarts, stale targets, target hand-off), both
// hand-driven and on the real socket thread.

#include "stream/alloc_counter.hpp"
#include "stream/stream_test_utils.hpp"

#include <pliant/stream/egm_channel.hpp>

#include <gtest/gtest.h>

#include <cstdlib>
#include <thread>
#include <vector>

namespace pliant {
namespace {

using testing::AllocationCounter;
using testing::FakeController;
using testing::Joints7;
using testing::loopback_config;
using testing::robot_message;

TEST(StreamAllocation, TheCounterCounts) {
  // the compiler may drop unused allocations: let the pointers escape
  auto escape = [](void* p) { asm volatile("" : : "g"(p) : "memory"); };
  AllocationCounter counter;
  auto* p = new int(3);
  escape(p);
  delete p;
  std::vector<double> v(100);
  escape(v.data());
  void* m = std::malloc(64);  // through the linker wrap
  escape(m);
  std::free(m);
  EXPECT_EQ(counter.count(), 3u);
}

// One iteration of the controller's side plus one service() of the channel.
void cycle(EgmChannel& ch, FakeController& ctrl, FakeController& intruder, std::uint32_t i, std::uint32_t& seq,
           const Joints7& target) {
  const Joints7 home = yumi_home_pose(Arm::LEFT);
  if (i % 10 == 0) ch.set_target(target.data());  // the Python side's hand-off
  if (i % 97 == 5) {
    const std::uint8_t junk[] = {0x0a, 0xff, 0x01};
    ctrl.send_bytes(junk, sizeof junk, ch.port());
  }
  if (i % 89 == 7) intruder.send(robot_message(0, home), ch.port());
  if (i % 31 == 3) ctrl.send(robot_message(seq, home), ch.port());  // a duplicate follows
  if (i % 400 == 200) seq = 0;                                      // controller restart
  if (i % 53 == 11) seq += 3;                                       // lost messages
  if (i % 700 == 350) ch.clear_target();
  egm::EgmRobot msg = robot_message(seq++, home);
  if (i % 61 == 13) msg.has_header = false;  // unusable
  ctrl.send(msg, ch.port());
  ch.service(0.5);
  egm::EgmSensor reply;
  while (ctrl.receive(reply, 0.0)) {
  }
}

TEST(StreamAllocation, PerPacketPathIsAllocationFree) {
  FakeController ctrl, intruder;
  ChannelConfig cfg = loopback_config(Arm::LEFT, ctrl.port());
  cfg.target_timeout = 0.02;  // some cycles run stale
  cfg.send_speed_ref = true;
  EgmChannel ch(cfg);
  ch.open();
  Joints7 target = yumi_home_pose(Arm::LEFT);
  for (double& q : target) q += 0.4;
  std::uint32_t seq = 0;
  for (std::uint32_t i = 0; i < 50; ++i) cycle(ch, ctrl, intruder, i, seq, target);  // warm-up
  std::uint64_t allocations;
  {
    AllocationCounter counter;
    for (std::uint32_t i = 50; i < 2550; ++i) {
      cycle(ch, ctrl, intruder, i, seq, target);
      if (i % 500 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(30));  // stale
    }
    allocations = counter.count();
  }
  EXPECT_EQ(allocations, 0u);
  // and every branch was taken
  const ChannelSnapshot s = ch.snapshot();
  EXPECT_GT(s.counters.replies, 2000u);
  EXPECT_GT(s.counters.malformed, 0u);
  EXPECT_GT(s.counters.foreign, 0u);
  EXPECT_GT(s.counters.duplicates, 0u);
  EXPECT_GT(s.counters.unusable, 0u);
  EXPECT_GT(s.counters.restarts, 0u);
  EXPECT_GT(s.counters.lost, 0u);
  EXPECT_GT(s.counters.stale_replies, 0u);
}

TEST(StreamAllocation, SocketThreadIsAllocationFree) {
  FakeController ctrl;
  EgmChannel ch(loopback_config(Arm::LEFT, ctrl.port()));
  ch.start();  // creating the thread allocates; the loop must not
  Joints7 target = yumi_home_pose(Arm::LEFT);
  for (double& q : target) q -= 0.3;
  std::uint32_t seq = 0;
  egm::EgmSensor reply;
  for (int i = 0; i < 20; ++i) {
    ctrl.send(robot_message(seq++, yumi_home_pose(Arm::LEFT)), ch.port());
    ctrl.receive(reply, 1.0);
  }
  std::uint64_t allocations;
  int replies = 0;
  {
    AllocationCounter counter;
    for (int i = 0; i < 500; ++i) {
      ch.set_target(target.data());
      ctrl.send(robot_message(seq++, yumi_home_pose(Arm::LEFT)), ch.port());
      replies += ctrl.receive(reply, 1.0);
    }
    allocations = counter.count();
  }
  ch.stop();
  EXPECT_EQ(allocations, 0u);
  EXPECT_GT(replies, 450);
}

}  // namespace
}  // namespace pliant
