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
