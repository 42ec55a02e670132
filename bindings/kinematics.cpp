#include "common.hpp"

#include <pliant/kinematics/collision_model.hpp>
#include <pliant/kinematics/kinematics.hpp>
#include <pliant/kinematics/urdf_loader.hpp>
#include <pliant/common/timer.hpp>

#include <algorithm>
#include <map>

namespace pliant::bindings {
namespace {

using Mat4 = Eigen::Matrix<double, 4, 4, Eigen::RowMajor>;

Mat4 to_matrix(const Eigen::Isometry3d& T) { return T.matrix(); }


// (n_links, 4, 4) poses as a flat (n_links * 4, 4) row-major array; the Python layer reshapes.
Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor> stacked_poses(const RobotData& d) {
  Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor> out(4 * static_cast<Index>(d.link_poses.size()), 4);
  for (size_t i = 0; i < d.link_poses.size(); ++i) out.middleRows<4>(4 * static_cast<Index>(i)) = d.link_poses[i].matrix();
  return out;
}

}  // namespace

void bind_kinematics(nb::module_& m) {
  nb::enum_<JointType>(m, "JointType")
      .value("FIXED", JointType::FIXED)
      .value("REVOLUTE", JointType::REVOLUTE)
      .value("CONTINUOUS", JointType::CONTINUOUS)
      .value("PRISMATIC", JointType::PRISMATIC);

  nb::class_<VisualShape> vs(m, "VisualShape", "A display shape of a link (link frame, metres).");
  nb::enum_<VisualShape::Kind>(vs, "Kind")
      .value("BOX", VisualShape::Kind::BOX)
      .value("CYLINDER", VisualShape::Kind::CYLINDER)
      .value("SPHERE", VisualShape::Kind::SPHERE)
      .value("MESH", VisualShape::Kind::MESH);
  vs.def_ro("kind", &VisualShape::kind)
      .def_prop_ro("origin", [](const VisualShape& s) { return to_matrix(s.origin); }, "(4, 4) shape frame in the link frame")
      .def_ro("size", &VisualShape::size, "box: edge lengths; cylinder: (r, r, length); sphere: (r, r, r)")
      .def_ro("mesh_path", &VisualShape::mesh_path)
      .def_ro("mesh_scale", &VisualShape::mesh_scale)
      .def_ro("rgba", &VisualShape::rgba);

  nb::class_<Link>(m, "Link")
      .def_ro("name", &Link::name)
      .def_ro("parent_joint", &Link::parent_joint)
      .def_ro("visuals", &Link::visuals)
      .def_ro("collisions", &Link::collisions, "collision geometry as the URDF gives it (VisualShape records)");

  nb::class_<Joint>(m, "Joint")
      .def_ro("name", &Joint::name)
      .def_ro("type", &Joint::type)
      .def_ro("parent_link", &Joint::parent_link)
      .def_ro("child_link", &Joint::child_link)
      .def_prop_ro("origin", [](const Joint& j) { return to_matrix(j.origin); }, "(4, 4) joint frame in the parent link frame")
      .def_ro("axis", &Joint::axis)
      .def_ro("q_index", &Joint::q_index)
      .def_ro("is_mimic", &Joint::is_mimic)
      .def_ro("multiplier", &Joint::multiplier)
      .def_ro("offset", &Joint::offset)
      .def_ro("lower", &Joint::lower)
      .def_ro("upper", &Joint::upper)
      .def_ro("velocity_limit", &Joint::velocity_limit)
      .def_ro("effort_limit", &Joint::effort_limit);

  nb::class_<RobotModel>(m, "RobotModel", "Immutable kinematic tree parsed from URDF.")
      .def_prop_ro("name", &RobotModel::name)
      .def_prop_ro("nq", &RobotModel::nq)
      .def_prop_ro("num_links", &RobotModel::num_links)
      .def_prop_ro("links", &RobotModel::links)
      .def_prop_ro("joints", &RobotModel::joints)
      .def("link_names", &RobotModel::link_names)
      .def("coordinate_names", &RobotModel::coordinate_names)
      .def("link_index", &RobotModel::link_index, "name"_a)
      .def("joint_index", &RobotModel::joint_index, "name"_a)
      .def("coordinate_index", &RobotModel::coordinate_index, "name"_a)
      .def("lower_limits", &RobotModel::lower_limits)
      .def("upper_limits", &RobotModel::upper_limits)
      .def("velocity_limits", &RobotModel::velocity_limits);

  m.def("load_urdf_file", &load_urdf_file, "path"_a,
        "Parse a URDF file. Raises ValueError naming the line or joint for malformed input.");
  m.def("load_urdf_string", &load_urdf_string, "xml"_a, "source"_a = "<string>",
        "Parse URDF text. Raises ValueError naming the line or joint for malformed input.");

  nb::class_<RobotData>(m, "RobotData", "Forward-kinematics workspace of one model (one per thread).")
      .def(nb::init<const RobotModel&>(), "model"_a)
      .def_ro("q", &RobotData::q)
      .def_ro("valid", &RobotData::valid)
      .def("link_poses", &stacked_poses, "(n_links * 4, 4) stacked world poses of the last FK");

  m.def("forward_kinematics", &forward_kinematics, "model"_a, "data"_a, "q"_a,
        "World poses of all links at q into data.");
  m.def(
      "point_jacobian",
      [](const RobotModel& model, const RobotData& data, int link, const Vec3& p) {
        Mat3X J(3, model.nq());
        point_jacobian(model, data, link, p, J);
        return J;
      },
      "model"_a, "data"_a, "link"_a, "point"_a,
      "3 x nq world-frame Jacobian of a point fixed in a link (link frame coordinates, m).");
  m.def(
      "points_jacobian",
      [](const RobotModel& model, const RobotData& data, int link, ConstRef<MatX3> pts) {
        MatX J(3 * pts.rows(), model.nq());
        points_jacobian(model, data, link, pts, J);
        return J;
      },
      "model"_a, "data"_a, "link"_a, "points"_a, "3k x nq Jacobian of k points fixed in a link.");
  m.def(
      "frame_jacobian",
      [](const RobotModel& model, const RobotData& data, int link, ConstRef<Eigen::Matrix4d> offset) {
        Mat6X J(6, model.nq());
        frame_jacobian(model, data, link, rigid_transform(offset, "frame_jacobian: offset"), J);
        return J;
      },
      "model"_a, "data"_a, "link"_a, "offset"_a,
      "6 x nq Jacobian [linear velocity of the frame origin; angular velocity], both in world axes.");
  m.def(
      "frame_jacobian",  // the link frame itself: no 4x4 to convert (about 1 us of a 1.3 us call)
      [](const RobotModel& model, const RobotData& data, int link) {
        Mat6X J(6, model.nq());
        frame_jacobian(model, data, link, Eigen::Isometry3d::Identity(), J);
        return J;
      },
      "model"_a, "data"_a, "link"_a, "The same for the link frame itself.");

  // The public Robot's calls: q in, FK only when q changed (update_forward_kinematics), one
  // crossing of the boundary per call, because Python call overhead is most of their cost.
  m.def("update_forward_kinematics", &update_forward_kinematics, "model"_a, "data"_a, "q"_a,
        "forward_kinematics unless data already holds the FK of exactly this q.");
  // Results go into arrays the caller made with numpy: creating a numpy array from C++ costs
  // about 0.8 us, several times the kernels themselves.
  m.def(
      "link_poses_into",
      [](const RobotModel& model, RobotData& data, ConstRef<VecX> q,
         nb::ndarray<double, nb::ndim<3>, nb::c_contig, nb::device::cpu> out) {
        if (out.shape(0) != static_cast<size_t>(model.num_links()) || out.shape(1) != 4 || out.shape(2) != 4)
          throw_invalid("link_poses_into: out must have shape (", model.num_links(), ", 4, 4)");
        update_forward_kinematics(model, data, q);
        for (size_t i = 0; i < data.link_poses.size(); ++i)
          Eigen::Map<Mat4>(out.data() + 16 * i) = data.link_poses[i].matrix();
      },
      "model"_a, "data"_a, "q"_a, "out"_a.noconvert(), "World poses of all links at q into out (n_links, 4, 4).");
  using JacobianOut = nb::ndarray<double, nb::shape<6, -1>, nb::f_contig, nb::device::cpu>;
  auto jacobian_out = [](const RobotModel& model, JacobianOut& out) {
    if (out.shape(1) != static_cast<size_t>(model.nq()))
      throw_invalid("frame_jacobian_into: out must have shape (6, ", model.nq(), ")");
    return Eigen::Map<Mat6X>(out.data(), 6, model.nq());
  };
  m.def(
      "frame_jacobian_into",
      [jacobian_out](const RobotModel& model, RobotData& data, ConstRef<VecX> q, int link, JacobianOut out) {
        update_forward_kinematics(model, data, q);
        frame_jacobian(model, data, link, Eigen::Isometry3d::Identity(), jacobian_out(model, out));
      },
      "model"_a, "data"_a, "q"_a, "link"_a, "out"_a.noconvert(), "frame_jacobian of the link frame at q into out (6, nq), Fortran order.");
  m.def(
      "frame_jacobian_into",
      [jacobian_out](const RobotModel& model, RobotData& data, ConstRef<VecX> q, int link, JacobianOut out,
                     ConstRef<Eigen::Matrix4d> offset) {
        update_forward_kinematics(model, data, q);
        frame_jacobian(model, data, link, rigid_transform(offset, "frame_jacobian: offset"), jacobian_out(model, out));
      },
      "model"_a, "data"_a, "q"_a, "link"_a, "out"_a.noconvert(), "offset"_a,
      "frame_jacobian of a frame attached to the link at q into out (6, nq), Fortran order.");
  m.def(
      "kinematics_into",
      [](const RobotModel& model, RobotData& data, ConstRef<VecX> q, ConstRef<VecXi> links,
         nb::ndarray<double, nb::ndim<3>, nb::c_contig, nb::device::cpu> poses,
         nb::ndarray<double, nb::ndim<3>, nb::c_contig, nb::device::cpu> jacobians) {
        const auto nq = static_cast<size_t>(model.nq());
        if (poses.shape(0) != static_cast<size_t>(model.num_links()) || poses.shape(1) != 4 || poses.shape(2) != 4)
          throw_invalid("kinematics_into: poses must have shape (", model.num_links(), ", 4, 4)");
        if (jacobians.shape(0) != static_cast<size_t>(links.size()) || jacobians.shape(1) != 6 || jacobians.shape(2) != nq)
          throw_invalid("kinematics_into: jacobians must have shape (", links.size(), ", 6, ", nq, ")");
        for (Index i = 0; i < links.size(); ++i)
          if (links[i] < 0 || links[i] >= model.num_links())
            throw_out_of_range("kinematics_into: link index ", links[i], " outside [0, ", model.num_links(), ")");
        update_forward_kinematics(model, data, q);
        for (size_t i = 0; i < data.link_poses.size(); ++i)
          Eigen::Map<Mat4>(poses.data() + 16 * i) = data.link_poses[i].matrix();
        Mat6X J(6, model.nq());
        using RowMajor6X = Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>;
        for (Index i = 0; i < links.size(); ++i) {
          frame_jacobian(model, data, static_cast<int>(links[i]), Eigen::Isometry3d::Identity(), J);
          Eigen::Map<RowMajor6X>(jacobians.data() + 6 * nq * static_cast<size_t>(i), 6, model.nq()) = J;
        }
      },
      "model"_a, "data"_a, "q"_a, "links"_a, "poses"_a.noconvert(), "jacobians"_a.noconvert(),
      "World poses of all links (n_links, 4, 4) and the frame Jacobians of `links` (k, 6, nq) at q, in one call.");
  m.def(
      "point_jacobian_at",
      [](const RobotModel& model, RobotData& data, ConstRef<VecX> q, int link, const Vec3& p) {
        update_forward_kinematics(model, data, q);
        Mat3X J(3, model.nq());
        point_jacobian(model, data, link, p, J);
        return J;
      },
      "model"_a, "data"_a, "q"_a, "link"_a, "point"_a, "point_jacobian at q.");
  m.def(
      "points_jacobian_at",
      [](const RobotModel& model, RobotData& data, ConstRef<VecX> q, int link, ConstRef<MatX3> pts) {
        update_forward_kinematics(model, data, q);
        MatX J(3 * pts.rows(), model.nq());
        points_jacobian(model, data, link, pts, J);
        return J;
      },
      "model"_a, "data"_a, "q"_a, "link"_a, "points"_a, "points_jacobian at q.");

  // Timing loop in C++ for `pliant bench kinematics` (Python call overhead would dominate).
  m.def(
      "benchmark_kinematics",
      [](const RobotModel& model, ConstRef<VecX> q, std::vector<int> frame_links, int point_link,
         ConstRef<MatX3> points, int repeats) {
        RobotData data(model);
        Mat6X J6(6, model.nq());
        MatX Jp(3 * points.rows(), model.nq());
        std::vector<double> fk, frames, pts;
        for (int r = 0; r < repeats; ++r) {
          Timer t0;
          forward_kinematics(model, data, q);
          const double a = t0.seconds();
          for (int link : frame_links) frame_jacobian(model, data, link, Eigen::Isometry3d::Identity(), J6);
          const double b = t0.seconds();
          points_jacobian(model, data, point_link, points, Jp);
          const double c = t0.seconds();
          fk.push_back(a);
          frames.push_back(b);
          pts.push_back(c - b);
        }
        auto median_us = [](std::vector<double> v) {
          std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
          return v[v.size() / 2] * 1e6;
        };
        std::map<std::string, double> out;
        out["fk_us"] = median_us(fk);
        out["fk_frames_us"] = median_us(frames);
        out["points_jacobian_us"] = median_us(pts);
        return out;
      },
      "model"_a, "q"_a, "frame_links"_a, "point_link"_a, "points"_a, "repeats"_a = 20000,
      "Median microseconds of FK, FK + frame Jacobians of frame_links, and a points Jacobian.");

  nb::class_<CollisionSphere>(m, "CollisionSphere")
      .def_ro("link", &CollisionSphere::link)
      .def_ro("center", &CollisionSphere::center)
      .def_ro("radius", &CollisionSphere::radius);

  nb::class_<CollisionModel>(m, "CollisionModel", "Spheres fixed to links and the pairs checked for self-collision.")
      .def_static("from_file", &CollisionModel::from_file, "model"_a, "path"_a)
      .def_static("from_string", &CollisionModel::from_string, "model"_a, "text"_a, "source"_a = "<string>")
      .def_prop_ro("num_spheres", &CollisionModel::num_spheres)
      .def_prop_ro("num_pairs", &CollisionModel::num_pairs)
      .def_prop_ro("spheres", &CollisionModel::spheres)
      .def_prop_ro("pairs", &CollisionModel::pairs)
      .def(
          "pair",
          [](const CollisionModel& c, int k) {
            if (k < 0 || k >= c.num_pairs())
              throw nb::index_error(
                  ("pair " + std::to_string(k) + " outside [0, " + std::to_string(c.num_pairs()) + ")").c_str());
            return c.pairs()[static_cast<size_t>(k)];
          },
          "k"_a, "The sphere indices (i, j) of pair k, without converting all pairs as .pairs does.")
      .def(
          "centers",
          [](const CollisionModel& c, const RobotData& d) {
            MatX3 out(c.num_spheres(), 3);
            c.centers(d, out);
            return out;
          },
          "data"_a)
      .def(
          "distances",
          [](const CollisionModel& c, const RobotData& d) {
            VecX out(c.num_pairs());
            c.distances(d, out);
            return out;
          },
          "data"_a, "Signed distances |s_i - s_j| - (r_i + r_j) of all pairs (m).")
      .def(
          "distance_jacobian",
          [](const CollisionModel& c, const RobotModel& model, const RobotData& d) {
            MatX out(c.num_pairs(), model.nq());
            c.distance_jacobian(model, d, out);
            return out;
          },
          "model"_a, "data"_a, "(#pairs, nq) Jacobian of the signed distances.");
}

}  // namespace pliant::bindings
