#include <pliant/kinematics/collision_model.hpp>
#include <pliant/kinematics/urdf_loader.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <initializer_list>
#include <random>
#include <set>

namespace pliant {
namespace {

// Two 2-link arms on a base; the hands carry fixed tool links.
const char* kTwoArms = R"(<robot name="two_arms">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="ltool"/><link name="r1"/><link name="r2"/>
  <joint name="lj1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0.2 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="lj2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.3 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="lt" type="fixed"><parent link="l2"/><child link="ltool"/><origin xyz="0.3 0 0"/></joint>
  <joint name="rj1" type="revolute"><parent link="base"/><child link="r1"/><origin xyz="0 -0.2 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="rj2" type="revolute"><parent link="r1"/><child link="r2"/><origin xyz="0.3 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
</robot>)";

const char* kSpheres = R"(# test spheres
sphere base 0 0 0 0.05
sphere l1 0.15 0 0 0.04
sphere l2 0.15 0 0 0.04
sphere ltool 0 0 0 0.03   # same rigid body as l2
sphere r1 0.15 0 0 0.04
sphere r2 0.15 0 0 0.04
ignore base r2
)";

// spheres_per_link random spheres on each of the links, about their frames' origins
std::vector<CollisionSphere> random_spheres(const RobotModel& m, std::initializer_list<const char*> links,
                                            int spheres_per_link, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-0.15, 0.15), r(0.01, 0.05);
  std::vector<CollisionSphere> spheres;
  for (const char* link : links)
    for (int k = 0; k < spheres_per_link; ++k) spheres.push_back({m.link_index(link), Vec3(u(rng), u(rng), u(rng)), r(rng)});
  return spheres;
}

// the clustered tests' poses of the two arms
const double kPoseAngles[] = {-1.5, 0.0, 0.8, 2.5};
VecX pose(double a) { return (VecX(4) << a, 1.0 - a, -0.5 * a, a).finished(); }

TEST(CollisionModel, PairsSkipSameBodyAdjacentAndIgnored) {
  const RobotModel m = load_urdf_string(kTwoArms);
  const CollisionModel c = CollisionModel::from_string(m, kSpheres);
  EXPECT_EQ(c.num_spheres(), 6);
  EXPECT_EQ(c.body_of_link()[static_cast<size_t>(m.link_index("ltool"))], c.body_of_link()[static_cast<size_t>(m.link_index("l2"))]);
  // spheres: 0 base, 1 l1, 2 l2, 3 ltool, 4 r1, 5 r2
  std::set<std::pair<int, int>> expected{{0, 2}, {0, 3}, {1, 4}, {1, 5}, {2, 4}, {2, 5}, {3, 4}, {3, 5}};
  std::set<std::pair<int, int>> got(c.pairs().begin(), c.pairs().end());
  EXPECT_EQ(got, expected);
}

TEST(CollisionModel, IgnoreDropsOnlyTheTwoLinksSpheres) {
  // l2 and ltool form one rigid body; ignoring l2-r2 keeps ltool-r2 checked
  const RobotModel m = load_urdf_string(kTwoArms);
  const CollisionModel c = CollisionModel::from_string(m, std::string(kSpheres) + "ignore l2 r2\n");
  std::set<std::pair<int, int>> got(c.pairs().begin(), c.pairs().end());
  EXPECT_EQ(got, (std::set<std::pair<int, int>>{{0, 2}, {0, 3}, {1, 4}, {1, 5}, {2, 4}, {3, 4}, {3, 5}}));
}

TEST(CollisionModel, ContactsWithinAgreeWithAllDistances) {
  // the bounding-sphere skip must never drop a pair that is within the margin
  const RobotModel m = load_urdf_string(kTwoArms);
  const CollisionModel c = CollisionModel::from_string(m, kSpheres);
  RobotData d(m);
  for (double a : {-2.5, -1.0, 0.0, 0.7, 2.0}) {
    VecX q(4);
    q << a, 0.5 * a, -a, 1.0 - a;
    forward_kinematics(m, d, q);
    VecX all(c.num_pairs());
    c.distances(d, all);
    for (double margin : {0.0, 0.05, 0.2, 1.0}) {
      std::set<int> expected;
      for (int k = 0; k < c.num_pairs(); ++k)
        if (all[k] < margin) expected.insert(k);
      std::set<int> got;
      for (const SphereContact& s : c.contacts_within(d, margin)) {
        got.insert(s.pair);
        EXPECT_NEAR(s.distance.distance, all[s.pair], 1e-15);
      }
      EXPECT_EQ(got, expected) << "q0 " << a << " margin " << margin;
    }
  }
}

TEST(CollisionModel, ClusteredLinksSkipNothingWithinTheMargin) {
  // links with more spheres than one cluster holds: the cluster skips must still find every
  // pair and every point contact within the margin
  const RobotModel m = load_urdf_string(kTwoArms);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-0.15, 0.15);
  const std::vector<CollisionSphere> spheres = random_spheres(m, {"base", "l2", "ltool", "r2"}, 40, rng);
  const CollisionModel c(m, spheres);
  RobotData d(m);
  PlacedSpheres placed;
  for (double a : kPoseAngles) {
    forward_kinematics(m, d, pose(a));
    VecX all(c.num_pairs());
    c.distances(d, all);
    for (double margin : {-0.05, 0.0, 0.03, 0.2}) {
      std::set<int> expected, got;
      for (int k = 0; k < c.num_pairs(); ++k)
        if (all[k] < margin) expected.insert(k);
      for (const SphereContact& s : c.contacts_within(d, margin)) got.insert(s.pair);
      EXPECT_EQ(got, expected) << "q0 " << a << " margin " << margin;
    }
    c.place(d, placed);
    for (int t = 0; t < 20; ++t) {
      const Vec3 p(2 * u(rng), 2 * u(rng) + 0.2, u(rng));
      std::vector<PointContact> near;
      c.spheres_near_point(placed, p, 0.02, {}, near);
      std::set<int> expected, got;
      for (int s = 0; s < c.num_spheres(); ++s)
        if ((p - point_position(d, spheres[static_cast<size_t>(s)].link, spheres[static_cast<size_t>(s)].center)).norm() -
                spheres[static_cast<size_t>(s)].radius < 0.02)
          expected.insert(s);
      for (const PointContact& pc : near) got.insert(pc.sphere);
      EXPECT_EQ(got, expected);
    }
  }
}

TEST(CollisionModel, BoxBroadPhaseKeepsEveryPointContact) {
  // the links ruled out for a box of points hold no sphere within the margin of any of them: the
  // contacts of each point are those of the full query, bit for bit and in the same order. On
  // the one-sphere-a-link model a link's bound is its sphere, so a grid over the box (corners
  // included) finds any link the broad phase would wrongly rule out
  const RobotModel m = load_urdf_string(kTwoArms);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-0.15, 0.15);
  const std::vector<CollisionSphere> many = random_spheres(m, {"base", "l1", "l2", "ltool", "r1", "r2"}, 20, rng);
  std::vector<char> skip(static_cast<size_t>(m.num_links()), 0);
  skip[static_cast<size_t>(m.link_index("r1"))] = 1;
  int ruled_out = 0, contacts = 0;
  for (const CollisionModel& c : {CollisionModel::from_string(m, kSpheres), CollisionModel(m, many)}) {
    RobotData d(m);
    PlacedSpheres placed;
    for (double a : kPoseAngles) {
      forward_kinematics(m, d, pose(a));
      c.place(d, placed);
      for (int box = 0; box < 12; ++box) {
        const Vec3 lo(2 * u(rng) + 0.3, 2 * u(rng), u(rng));
        const Vec3 hi = lo + Vec3(0.1 + u(rng), 0.1 + u(rng), 0.1 + u(rng)).cwiseAbs();
        std::vector<Vec3> points;
        for (int i = 0; i <= 6; ++i)
          for (int j = 0; j <= 6; ++j)
            for (int k = 0; k <= 6; ++k)
              points.push_back(lo + (hi - lo).cwiseProduct(Vec3(i, j, k) / 6.0));
        for (double margin : {0.0, 0.03, 0.1, 0.2}) {
          std::vector<int> links, all;
          c.links_near_box(placed, lo, hi, margin, skip, links);
          c.links_near_box(placed, lo, hi, 1e300, skip, all);
          ruled_out += static_cast<int>(all.size() - links.size());
          for (const Vec3& p : points) {
            std::vector<PointContact> full, boxed;
            c.spheres_near_point(placed, p, margin, skip, full);
            c.spheres_near_point_on(placed, p, margin, links, boxed);
            ASSERT_EQ(boxed.size(), full.size()) << "margin " << margin;
            for (size_t k = 0; k < full.size(); ++k) {
              EXPECT_EQ(boxed[k].sphere, full[k].sphere);
              EXPECT_EQ(boxed[k].distance.distance, full[k].distance.distance);
              EXPECT_NE(c.spheres()[static_cast<size_t>(full[k].sphere)].link, m.link_index("r1"));
            }
            contacts += static_cast<int>(full.size());
          }
        }
      }
    }
  }
  EXPECT_GT(ruled_out, 0);  // the broad phase did rule links out
  EXPECT_GT(contacts, 0);   // and points did have contacts to keep
}

TEST(CollisionModel, SphereDistanceKernel) {
  const SphereDistance sd = sphere_distance(Vec3(0.3, 0.4, 0.0), 0.1, Vec3::Zero(), 0.2);
  EXPECT_NEAR(sd.distance, 0.2, 1e-15);
  EXPECT_LT((sd.normal - Vec3(0.6, 0.8, 0.0)).norm(), 1e-15);
  EXPECT_EQ(sphere_distance(Vec3::Zero(), 0.1, Vec3::Zero(), 0.1).normal, Vec3::UnitZ());
}

TEST(CollisionModel, DistanceAndJacobianMatchFiniteDifferences) {
  const RobotModel m = load_urdf_string(kTwoArms);
  const CollisionModel c = CollisionModel::from_string(m, kSpheres);
  RobotData d(m);
  VecX q(4);
  q << 0.4, -0.9, -0.3, 1.1;
  forward_kinematics(m, d, q);
  VecX dist(c.num_pairs());
  c.distances(d, dist);
  MatX J(c.num_pairs(), m.nq());
  c.distance_jacobian(m, d, J);
  const double h = 1e-7;
  for (int k = 0; k < m.nq(); ++k) {
    VecX qp = q, qm = q;
    qp[k] += h;
    qm[k] -= h;
    VecX dp(c.num_pairs()), dm(c.num_pairs());
    forward_kinematics(m, d, qp);
    c.distances(d, dp);
    forward_kinematics(m, d, qm);
    c.distances(d, dm);
    EXPECT_LT(((dp - dm) / (2 * h) - J.col(k)).cwiseAbs().maxCoeff(), 1e-7);
  }
}

TEST(CollisionModel, ReportsOverlapWhenHandsMeet) {
  const RobotModel m = load_urdf_string(kTwoArms);
  const CollisionModel c = CollisionModel::from_string(m, kSpheres);
  RobotData d(m);
  VecX apart(4), crossed(4);
  apart << 0.6, 0.0, -0.6, 0.0;
  // the elbows meet on the centre line and the forearms fold into each other
  const double meet = -std::asin(0.2 / 0.3);
  crossed << meet, 0.8, -meet, -0.8;
  VecX dist(c.num_pairs());
  forward_kinematics(m, d, apart);
  c.distances(d, dist);
  EXPECT_GT(dist.minCoeff(), 0.0);
  forward_kinematics(m, d, crossed);
  c.distances(d, dist);
  EXPECT_LT(dist.minCoeff(), 0.0);
  EXPECT_FALSE(c.pairs_within(d, 0.0).empty());
}

TEST(CollisionModel, FileErrorsNameTheLine) {
  const RobotModel m = load_urdf_string(kTwoArms);
  auto expect_error = [&](const std::string& text, const std::string& fragment) {
    try {
      CollisionModel::from_string(m, text, "s.txt");
      FAIL() << fragment;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  expect_error("sphere base 0 0 0 0.1\nsphere hand 0 0 0 0.1\n", "s.txt:2: unknown link 'hand'");
  expect_error("sphere base 0 0 0\n", "s.txt:1: expected 'sphere");
  expect_error("sphere base 0 0 0 -1\n", "s.txt:1: sphere needs");
  expect_error("cube base 0 0 0 1\n", "s.txt:1: unknown entry 'cube'");
  expect_error("# nothing\n", "no spheres");
}

}  // namespace
}  // namespace pliant
