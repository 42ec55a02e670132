// The chain-order <-> controller-order mapping and the YuMi limits (yumi_facts.md sections 6, 7).

#include "stream/stream_test_utils.hpp"

#include <pliant/stream/yumi_joints.hpp>

#include <gtest/gtest.h>

namespace pliant {
namespace {

using testing::deg;

TEST(YumiJoints, ChainPositionThreeIsAxisSeven) {
  EXPECT_EQ(kChainToAbbAxis, (std::array<int, 7>{1, 2, 7, 3, 4, 5, 6}));
  for (int c = 0; c < kArmJoints; ++c) EXPECT_EQ(kAbbAxisToChain[kChainToAbbAxis[c] - 1], c);
}

TEST(YumiJoints, MappingBothWaysForBothArms) {
  // chain value c+1 (deg) at chain index c, so every slot is identifiable
  for (Arm arm : {Arm::LEFT, Arm::RIGHT}) {
    const double sign = arm == Arm::LEFT ? 1.0 : -1.0;
    double chain[7];
    for (int c = 0; c < 7; ++c) chain[c] = deg(sign * (c + 1));
    double joints6[6], axis7 = 0;
    chain_to_egm(chain, joints6, axis7);
    // EGM joints[0..5] = ABB axes 1..6 = chain positions 1, 2, 4, 5, 6, 7
    const double expected[6] = {1, 2, 4, 5, 6, 7};
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(joints6[i], sign * expected[i], 1e-12) << "EGM joints[" << i << "]";
    EXPECT_NEAR(axis7, sign * 3.0, 1e-12);  // externalJoints[0] = ABB axis 7 = chain position 3
    double back[7];
    egm_to_chain(joints6, axis7, back);
    for (int c = 0; c < 7; ++c) EXPECT_NEAR(back[c], chain[c], 1e-15);
  }
}

TEST(YumiJoints, HomePoseMatchesTheRapidJointtarget) {
  // RAPID [[0, -130, 30, 0, 40, 0], [+-135, 9E9, ...]]
  for (Arm arm : {Arm::LEFT, Arm::RIGHT}) {
    const auto home = yumi_home_pose(arm);
    double j6[6], a7;
    chain_to_egm(home.data(), j6, a7);
    const double rax[6] = {0, -130, 30, 0, 40, 0};
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(j6[i], rax[i], 1e-12);
    EXPECT_NEAR(a7, arm == Arm::LEFT ? 135 : -135, 1e-12);
  }
}

TEST(YumiJoints, LimitsInChainOrder) {
  const ArmLimits& l = yumi_limits();
  // chain order = ABB axes 1, 2, 7, 3, 4, 5, 6
  const double lo[7] = {-168.5, -143.5, -168.5, -123.5, -290, -88, -229};
  const double hi[7] = {168.5, 43.5, 168.5, 80, 290, 138, 229};
  const double v[7] = {180, 180, 180, 180, 400, 400, 400};
  for (int c = 0; c < 7; ++c) {
    EXPECT_NEAR(l.lower[c], deg(lo[c]), 1e-12);
    EXPECT_NEAR(l.upper[c], deg(hi[c]), 1e-12);
    EXPECT_NEAR(l.max_velocity[c], deg(v[c]), 1e-12);
  }
  EXPECT_STREQ(mech_unit_name(Arm::LEFT), "ROB_L");
  EXPECT_STREQ(mech_unit_name(Arm::RIGHT), "ROB_R");
}

}  // namespace
}  // namespace pliant
