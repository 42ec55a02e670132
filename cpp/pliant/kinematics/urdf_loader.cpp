#include "urdf_loader.hpp"

#include <pliant/common/errors.hpp>
#include <pliant/common/text_file.hpp>

#include <console_bridge/console.h>
#include <tinyxml.h>
#include <urdf_parser/urdf_parser.h>

#include <algorithm>
#include <functional>
#include <map>
#include <mutex>
#include <set>

namespace pliant {
namespace {

// urdfdom reports its reasons through console_bridge; collect them instead of printing.
class CollectingHandler final : public console_bridge::OutputHandler {
 public:
  void log(const std::string& text, console_bridge::LogLevel level, const char*, int) override {
    if (level >= console_bridge::CONSOLE_BRIDGE_LOG_WARN) messages += (messages.empty() ? "" : "; ") + text;
  }
  std::string messages;
};

std::mutex& console_mutex() {
  static std::mutex m;
  return m;
}

const char* attr(const TiXmlElement* e, const char* name) {
  const char* v = e->Attribute(name);
  return v != nullptr ? v : "";
}

// Structural checks on the XML itself, where line numbers are still known. Returns the joints'
// positions in the document, which fix the order of coordinates.
std::map<std::string, int> check_xml(const std::string& xml, const std::string& source) {
  std::map<std::string, int> order;
  TiXmlDocument doc;
  doc.Parse(xml.c_str());
  if (doc.Error())
    throw_invalid(source, ":", doc.ErrorRow(), ": malformed XML: ", doc.ErrorDesc());
  const TiXmlElement* robot = doc.RootElement();
  if (robot == nullptr || std::string(robot->Value()) != "robot")
    throw_invalid(source, ": the root element must be <robot>");
  std::set<std::string> link_names;
  std::vector<std::string> link_order;
  for (const TiXmlElement* l = robot->FirstChildElement("link"); l; l = l->NextSiblingElement("link")) {
    const std::string name = attr(l, "name");
    if (name.empty()) throw_invalid(source, ":", l->Row(), ": <link> without a name");
    if (!link_names.insert(name).second) throw_invalid(source, ":", l->Row(), ": link '", name, "' is defined twice");
    link_order.push_back(name);
  }
  if (link_names.empty()) throw_invalid(source, ": <robot> has no <link>: a robot needs at least one link");
  std::map<std::string, std::string> parent_of;
  std::map<std::string, std::vector<std::string>> children_of;
  for (const TiXmlElement* j = robot->FirstChildElement("joint"); j; j = j->NextSiblingElement("joint")) {
    const std::string name = attr(j, "name");
    const std::string type = attr(j, "type");
    const int row = j->Row();
    if (name.empty()) throw_invalid(source, ":", row, ": <joint> without a name");
    if (type == "floating" || type == "planar")
      throw_invalid(source, ":", row, ": joint '", name, "' has type '", type,
                    "', which pliant does not support (revolute, continuous, prismatic, fixed)");
    if (type != "revolute" && type != "continuous" && type != "prismatic" && type != "fixed")
      throw_invalid(source, ":", row, ": joint '", name, "' has unknown type '", type, "'");
    const TiXmlElement* parent = j->FirstChildElement("parent");
    const TiXmlElement* child = j->FirstChildElement("child");
    if (parent == nullptr || child == nullptr)
      throw_invalid(source, ":", row, ": joint '", name, "' needs both <parent link=...> and <child link=...>");
    const std::string p = attr(parent, "link"), c = attr(child, "link");
    if (!link_names.count(p)) throw_invalid(source, ":", row, ": joint '", name, "' has unknown parent link '", p, "'");
    if (!link_names.count(c)) throw_invalid(source, ":", row, ": joint '", name, "' has unknown child link '", c, "'");
    if (parent_of.count(c))
      throw_invalid(source, ":", row, ": link '", c, "' is the child of two joints ('", parent_of[c], "' and '", name,
                    "'): a kinematic tree allows one parent");
    parent_of[c] = name;
    children_of[p].push_back(c);
    order.emplace(name, static_cast<int>(order.size()));
    // the URDF spec requires <limit> here but defaults its lower and upper to 0
    if ((type == "revolute" || type == "prismatic") && j->FirstChildElement("limit") == nullptr)
      throw_invalid(source, ":", row, ": ", type, " joint '", name, "' needs <limit> (the URDF spec requires it; its lower and upper default to 0)");
  }
  // exactly one root, and every link reachable from it (otherwise there is a cycle)
  std::vector<std::string> roots;
  for (const auto& l : link_names)
    if (!parent_of.count(l)) roots.push_back(l);
  if (roots.empty()) throw_invalid(source, ": no root link: every link has a parent, so the joints form a cycle");
  if (roots.size() > 1) {
    std::string list;
    for (const auto& r : roots) list += (list.empty() ? "" : ", ") + r;
    throw_invalid(source, ": ", roots.size(), " root links (", list, "); a robot needs exactly one");
  }
  // one root and one parent per link still allows a cycle apart from the root's tree
  std::set<std::string> reached{roots[0]};
  std::vector<std::string> stack{roots[0]};
  while (!stack.empty()) {
    const std::string l = stack.back();
    stack.pop_back();
    for (const auto& c : children_of[l])
      if (reached.insert(c).second) stack.push_back(c);
  }
  if (reached.size() != link_names.size()) {
    std::string list;
    for (const auto& l : link_order)
      if (!reached.count(l)) list += (list.empty() ? "" : ", ") + l;
    throw_invalid(source, ": links ", list, " are not connected to the root link '", roots[0],
                  "': their joints form a cycle");
  }
  return order;
}

Eigen::Isometry3d to_isometry(const urdf::Pose& p) {
  double x, y, z, w;
  p.rotation.getQuaternion(x, y, z, w);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::Quaterniond(w, x, y, z).normalized().toRotationMatrix();
  T.translation() = Vec3(p.position.x, p.position.y, p.position.z);
  return T;
}

VisualShape to_shape(const urdf::Pose& origin, const urdf::Geometry* g) {
  VisualShape s;
  s.origin = to_isometry(origin);
  switch (g->type) {
    case urdf::Geometry::BOX: {
      const auto* b = static_cast<const urdf::Box*>(g);
      s.kind = VisualShape::Kind::BOX;
      s.size = Vec3(b->dim.x, b->dim.y, b->dim.z);
      break;
    }
    case urdf::Geometry::CYLINDER: {
      const auto* c = static_cast<const urdf::Cylinder*>(g);
      s.kind = VisualShape::Kind::CYLINDER;
      s.size = Vec3(c->radius, c->radius, c->length);
      break;
    }
    case urdf::Geometry::SPHERE: {
      const auto* sp = static_cast<const urdf::Sphere*>(g);
      s.kind = VisualShape::Kind::SPHERE;
      s.size = Vec3::Constant(sp->radius);
      break;
    }
    case urdf::Geometry::MESH: {
      const auto* m = static_cast<const urdf::Mesh*>(g);
      s.kind = VisualShape::Kind::MESH;
      s.mesh_path = m->filename;
      s.mesh_scale = Vec3(m->scale.x, m->scale.y, m->scale.z);
      break;
    }
  }
  return s;
}

VisualShape to_visual(const urdf::Visual& v) {
  VisualShape s = to_shape(v.origin, v.geometry.get());
  if (v.material) s.rgba = Eigen::Vector4d(v.material->color.r, v.material->color.g, v.material->color.b, v.material->color.a);
  return s;
}

}  // namespace

RobotModel load_urdf_string(const std::string& xml, const std::string& source) {
  const std::map<std::string, int> order = check_xml(xml, source);
  urdf::ModelInterfaceSharedPtr urdf;
  std::string reasons;
  {
    std::lock_guard<std::mutex> lock(console_mutex());
    CollectingHandler handler;
    console_bridge::OutputHandler* previous = console_bridge::getOutputHandler();
    console_bridge::useOutputHandler(&handler);
    urdf = urdf::parseURDF(xml);
    console_bridge::useOutputHandler(previous);
    reasons = handler.messages;
  }
  if (!urdf) throw_invalid(source, ": urdfdom could not build the model: ", reasons.empty() ? "no reason given" : reasons);
  const urdf::LinkConstSharedPtr root = urdf->getRoot();
  if (!root) throw_invalid(source, ": no root link");

  // depth-first from the root, children in document order: each branch (arm) gets a contiguous
  // block of coordinates, in chain order
  std::vector<Link> links;
  std::vector<Joint> joints;
  std::function<void(const urdf::LinkConstSharedPtr&, int)> visit = [&](const urdf::LinkConstSharedPtr& l, int parent_joint) {
    const int id = static_cast<int>(links.size());
    Link link;
    link.name = l->name;
    link.parent_joint = parent_joint;
    for (const auto& v : l->visual_array)
      if (v && v->geometry) link.visuals.push_back(to_visual(*v));
    for (const auto& c : l->collision_array)
      if (c && c->geometry) link.collisions.push_back(to_shape(c->origin, c->geometry.get()));
    links.push_back(link);
    std::vector<urdf::JointSharedPtr> children(l->child_joints.begin(), l->child_joints.end());
    std::sort(children.begin(), children.end(),
              [&](const auto& a, const auto& b) { return order.at(a->name) < order.at(b->name); });
    for (const auto& uj : children) {
      Joint j;
      j.name = uj->name;
      switch (uj->type) {
        case urdf::Joint::REVOLUTE: j.type = JointType::REVOLUTE; break;
        case urdf::Joint::CONTINUOUS: j.type = JointType::CONTINUOUS; break;
        case urdf::Joint::PRISMATIC: j.type = JointType::PRISMATIC; break;
        case urdf::Joint::FIXED: j.type = JointType::FIXED; break;
        default: throw_invalid(source, ": joint '", uj->name, "' has an unsupported type");
      }
      j.parent_link = id;
      j.origin = to_isometry(uj->parent_to_joint_origin_transform);
      if (j.type != JointType::FIXED) {
        const Vec3 axis(uj->axis.x, uj->axis.y, uj->axis.z);
        if (!(axis.norm() > 1e-12)) throw_invalid(source, ": joint '", uj->name, "' has a zero axis");
        j.axis = axis.normalized();
      }
      if (uj->limits) {
        if (j.type == JointType::REVOLUTE || j.type == JointType::PRISMATIC) {
          j.lower = uj->limits->lower;
          j.upper = uj->limits->upper;
          if (!(j.lower <= j.upper))
            throw_invalid(source, ": joint '", uj->name, "' has lower limit ", j.lower, " above upper limit ", j.upper);
        }
        j.velocity_limit = uj->limits->velocity;
        j.effort_limit = uj->limits->effort;
      }
      if (uj->mimic) {
        j.is_mimic = true;
        j.mimic_of = uj->mimic->joint_name;
        j.multiplier = uj->mimic->multiplier;
        j.offset = uj->mimic->offset;
      }
      const int joint_id = static_cast<int>(joints.size());
      joints.push_back(j);
      joints.back().child_link = static_cast<int>(links.size());
      visit(urdf->getLink(uj->child_link_name), joint_id);
    }
  };
  visit(root, -1);
  return RobotModel(urdf->getName(), std::move(links), std::move(joints));
}

RobotModel load_urdf_file(const std::string& path) { return load_urdf_string(read_text_file(path, "URDF file"), path); }

}  // namespace pliant
