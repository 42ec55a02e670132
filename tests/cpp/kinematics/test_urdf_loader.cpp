#include <pliant/kinematics/urdf_loader.hpp>

#include <gtest/gtest.h>

namespace pliant {
namespace {

std::string robot(const std::string& body) { return "<?xml version=\"1.0\"?>\n<robot name=\"t\">\n" + body + "</robot>\n"; }

const char* kThreeLinks = R"(  <link name="base"/>
  <link name="a"/>
  <link name="b"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="2" velocity="3" effort="4"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="a"/><child link="b"/><origin xyz="1 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.5" velocity="0.1" effort="10"/>
  </joint>
)";

void expect_error(const std::string& xml, const std::string& fragment) {
  try {
    load_urdf_string(xml, "test.urdf");
    FAIL() << "expected an error containing '" << fragment << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(UrdfLoader, ReadsJointsLimitsAndOrder) {
  const RobotModel m = load_urdf_string(robot(kThreeLinks));
  EXPECT_EQ(m.name(), "t");
  EXPECT_EQ(m.num_links(), 3);
  EXPECT_EQ(m.nq(), 2);
  EXPECT_EQ(m.link_names()[0], "base");
  EXPECT_EQ(m.coordinate_names(), (std::vector<std::string>{"j1", "j2"}));
  EXPECT_DOUBLE_EQ(m.lower_limits()[0], -1.0);
  EXPECT_DOUBLE_EQ(m.upper_limits()[1], 0.5);
  EXPECT_DOUBLE_EQ(m.velocity_limits()[0], 3.0);
  EXPECT_EQ(m.joints()[1].type, JointType::PRISMATIC);
  EXPECT_THROW(m.link_index("nope"), std::out_of_range);
}

TEST(UrdfLoader, MalformedXmlNamesTheLine) {
  expect_error(robot(std::string(kThreeLinks) + "  <link name=\"c\">\n"), "test.urdf:");
  expect_error("<robot name=\"x\"><link name=\"a\"></robot>", "malformed XML");
  expect_error("<notrobot/>", "root element must be <robot>");
}

TEST(UrdfLoader, UnsupportedJointTypeNamesJointAndLine) {
  expect_error(robot(R"(  <link name="base"/>
  <link name="a"/>
  <joint name="free" type="floating"><parent link="base"/><child link="a"/></joint>
)"),
               "test.urdf:5: joint 'free' has type 'floating'");
}

TEST(UrdfLoader, RevoluteWithoutLimitNamesTheJoint) {
  expect_error(robot(R"(  <link name="base"/>
  <link name="a"/>
  <joint name="elbow" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/></joint>
)"),
               "revolute joint 'elbow' needs <limit");
}

TEST(UrdfLoader, CycleAndRootsAreReported) {
  expect_error(robot(R"(  <link name="a"/>
  <link name="b"/>
  <joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>
  <joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint>
)"),
               "no root link");
  expect_error(robot(R"(  <link name="a"/>
  <link name="b"/>
)"),
               "2 root links");
  expect_error(robot(R"(  <link name="a"/>
  <link name="b"/>
  <link name="c"/>
  <joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>
  <joint name="cb" type="fixed"><parent link="c"/><child link="b"/></joint>
)"),
               "child of two joints");
  expect_error(robot(R"(  <link name="a"/>
  <joint name="ab" type="fixed"><parent link="a"/><child link="ghost"/></joint>
)"),
               "unknown child link 'ghost'");
}

TEST(UrdfLoader, CycleApartFromTheRootIsReported) {
  // one root and one parent per link, yet b and c are joined only to each other
  expect_error(robot(R"(  <link name="a"/>
  <link name="b"/>
  <link name="c"/>
  <joint name="bc" type="fixed"><parent link="b"/><child link="c"/></joint>
  <joint name="cb" type="fixed"><parent link="c"/><child link="b"/></joint>
)"),
               "links b, c are not connected to the root link 'a'");
}

TEST(UrdfLoader, EmptyRobotSaysSo) { expect_error(robot(""), "<robot> has no <link>"); }

TEST(UrdfLoader, LimitWithoutLowerUpperDefaultsToZero) {
  // URDF spec: <limit> lower and upper are optional and default to 0
  const RobotModel m = load_urdf_string(robot(R"(  <link name="base"/>
  <link name="a"/>
  <link name="b"/>
  <joint name="r" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit velocity="2" effort="5"/></joint>
  <joint name="p" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/>
    <limit upper="0.4" velocity="1" effort="5"/></joint>
)"));
  ASSERT_EQ(m.nq(), 2);
  EXPECT_EQ(m.lower_limits()[0], 0.0);
  EXPECT_EQ(m.upper_limits()[0], 0.0);
  EXPECT_EQ(m.lower_limits()[1], 0.0);
  EXPECT_EQ(m.upper_limits()[1], 0.4);
  EXPECT_EQ(m.velocity_limits()[0], 2.0);
}

std::string mimic_robot(const std::string& joints) {
  return robot(R"(  <link name="base"/><link name="a"/><link name="b"/><link name="c"/>
)" + joints);
}

const char* kJ1 = R"(  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
)";
const char* kJ2 = R"(  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/><mimic joint="j1" multiplier="2" offset="0.1"/></joint>
)";
const char* kJ3 = R"(  <joint name="j3" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/><mimic joint="j2" multiplier="3" offset="0.2"/></joint>
)";

TEST(UrdfLoader, MimicOfMimicComposesInAnyDocumentOrder) {
  // j2 = 2 j1 + 0.1, j3 = 3 j2 + 0.2 = 6 j1 + 0.5, whichever joint the document lists first
  for (const std::string& joints : {std::string(kJ1) + kJ2 + kJ3, std::string(kJ3) + kJ2 + kJ1, std::string(kJ2) + kJ3 + kJ1}) {
    const RobotModel m = load_urdf_string(mimic_robot(joints));
    ASSERT_EQ(m.nq(), 1);
    const Joint& j3 = m.joints()[static_cast<size_t>(m.joint_index("j3"))];
    EXPECT_EQ(j3.q_index, 0);
    EXPECT_DOUBLE_EQ(j3.multiplier, 6.0);
    EXPECT_DOUBLE_EQ(j3.offset, 0.5);
    EXPECT_EQ(j3.mimic_of, "j2");
    const Joint& j2 = m.joints()[static_cast<size_t>(m.joint_index("j2"))];
    EXPECT_DOUBLE_EQ(j2.multiplier, 2.0);
    EXPECT_DOUBLE_EQ(j2.offset, 0.1);
  }
}

TEST(UrdfLoader, MimicCycleIsReported) {
  const std::string j1_mimics_j3 = R"(  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/><mimic joint="j3"/></joint>
)";
  expect_error(mimic_robot(j1_mimics_j3 + kJ2 + kJ3), "mimic joints form a cycle");
  const std::string mimics_ghost = R"(  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/><mimic joint="ghost"/></joint>
)";
  expect_error(mimic_robot(mimics_ghost + kJ2 + kJ3), "mimics unknown joint 'ghost'");
}

TEST(UrdfLoader, DirectoryIsNotAFile) {
  try {
    load_urdf_file(PLIANT_SOURCE_DIR);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("is a directory, not a URDF file"), std::string::npos) << e.what();
  }
}

TEST(UrdfLoader, MissingFile) {
  try {
    load_urdf_file("/nonexistent/robot.urdf");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/robot.urdf"), std::string::npos);
  }
}

}  // namespace
}  // namespace pliant
