#include "robot_model.hpp"

#include <pliant/common/errors.hpp>

#include <algorithm>

namespace pliant {

const char* to_string(JointType t) {
  switch (t) {
    case JointType::FIXED: return "fixed";
    case JointType::REVOLUTE: return "revolute";
    case JointType::CONTINUOUS: return "continuous";
    case JointType::PRISMATIC: return "prismatic";
  }
  return "unknown";
}

namespace {
std::string name_list(const std::vector<std::string>& names) {
  std::string s;
  for (size_t i = 0; i < names.size() && i < 40; ++i) s += (i ? ", " : "") + names[i];
  if (names.size() > 40) s += ", ...";
  return s;
}
}  // namespace

RobotModel::RobotModel(std::string name, std::vector<Link> links, std::vector<Joint> joints)
    : name_(std::move(name)), links_(std::move(links)), joints_(std::move(joints)) {
  if (links_.empty()) throw_invalid("RobotModel: no links");
  // coordinates: movable, non-mimic joints in joint order
  for (size_t j = 0; j < joints_.size(); ++j) {
    Joint& jt = joints_[j];
    if (jt.type != JointType::FIXED && !jt.is_mimic) {
      jt.q_index = nq_++;
      coordinate_joints_.push_back(static_cast<int>(j));
    }
  }
  // a mimic may follow another mimic: follow the chain to its coordinate joint, whatever the
  // document order, composing value = multiplier * source + offset along the way
  std::vector<double> multiplier(joints_.size()), offset(joints_.size());
  for (size_t j = 0; j < joints_.size(); ++j) {
    Joint& jt = joints_[j];
    if (!jt.is_mimic || jt.type == JointType::FIXED) continue;
    double m = 1.0, o = 0.0;
    std::vector<std::string> chain;
    const Joint* at = &jt;
    while (at->is_mimic) {
      if (std::find(chain.begin(), chain.end(), at->name) != chain.end()) {
        std::string list;
        for (const auto& n : chain) list += n + " -> ";
        throw_invalid("mimic joints form a cycle: ", list, at->name);
      }
      chain.push_back(at->name);
      // value(at) = at.multiplier * value(source) + at.offset
      o += m * at->offset;
      m *= at->multiplier;
      const Joint* src = nullptr;
      for (const Joint& other : joints_)
        if (other.name == at->mimic_of) src = &other;
      if (src == nullptr) throw_invalid("joint '", at->name, "' mimics unknown joint '", at->mimic_of, "'");
      if (src->type == JointType::FIXED)
        throw_invalid("joint '", at->name, "' mimics '", at->mimic_of, "', which is a fixed joint");
      at = src;
    }
    multiplier[j] = m;
    offset[j] = o;
    jt.q_index = at->q_index;
  }
  for (size_t j = 0; j < joints_.size(); ++j)
    if (joints_[j].is_mimic && joints_[j].type != JointType::FIXED) {
      joints_[j].multiplier = multiplier[j];
      joints_[j].offset = offset[j];
    }
  // support chains, walking joints in topological order
  support_.assign(links_.size(), {});
  for (size_t j = 0; j < joints_.size(); ++j) {
    const Joint& jt = joints_[j];
    if (jt.parent_link < 0 || jt.child_link < 0 || jt.parent_link >= num_links() || jt.child_link >= num_links())
      throw_invalid("RobotModel: joint '", jt.name, "' references a missing link");
    auto chain = support_[static_cast<size_t>(jt.parent_link)];
    if (jt.type != JointType::FIXED) chain.push_back(static_cast<int>(j));
    support_[static_cast<size_t>(jt.child_link)] = std::move(chain);
  }
}

std::vector<std::string> RobotModel::link_names() const {
  std::vector<std::string> out;
  for (const auto& l : links_) out.push_back(l.name);
  return out;
}

std::vector<std::string> RobotModel::coordinate_names() const {
  std::vector<std::string> out;
  for (int j : coordinate_joints_) out.push_back(joints_[static_cast<size_t>(j)].name);
  return out;
}

int RobotModel::link_index(const std::string& name) const {
  for (size_t i = 0; i < links_.size(); ++i)
    if (links_[i].name == name) return static_cast<int>(i);
  throw_out_of_range("robot '", name_, "' has no link '", name, "' (links: ", name_list(link_names()), ")");
}

int RobotModel::joint_index(const std::string& name) const {
  for (size_t i = 0; i < joints_.size(); ++i)
    if (joints_[i].name == name) return static_cast<int>(i);
  std::vector<std::string> names;
  for (const auto& j : joints_) names.push_back(j.name);
  throw_out_of_range("robot '", name_, "' has no joint '", name, "' (joints: ", name_list(names), ")");
}

int RobotModel::coordinate_index(const std::string& name) const {
  const Joint& j = joints_[static_cast<size_t>(joint_index(name))];
  if (j.q_index < 0) throw_out_of_range("joint '", name, "' is ", j.is_mimic ? "a mimic" : "a fixed", " joint, not a coordinate");
  return j.q_index;
}

VecX RobotModel::lower_limits() const {
  VecX v(nq_);
  for (int k = 0; k < nq_; ++k) v[k] = joints_[static_cast<size_t>(coordinate_joints_[static_cast<size_t>(k)])].lower;
  return v;
}

VecX RobotModel::upper_limits() const {
  VecX v(nq_);
  for (int k = 0; k < nq_; ++k) v[k] = joints_[static_cast<size_t>(coordinate_joints_[static_cast<size_t>(k)])].upper;
  return v;
}

VecX RobotModel::velocity_limits() const {
  VecX v(nq_);
  for (int k = 0; k < nq_; ++k)
    v[k] = joints_[static_cast<size_t>(coordinate_joints_[static_cast<size_t>(k)])].velocity_limit;
  return v;
}

RobotData::RobotData(const RobotModel& model)
    : q(VecX::Zero(model.nq())),
      link_poses(static_cast<size_t>(model.num_links()), Eigen::Isometry3d::Identity()),
      joint_axes(static_cast<size_t>(model.num_joints()), Vec3::UnitZ()),
      joint_origins(static_cast<size_t>(model.num_joints()), Vec3::Zero()) {}

}  // namespace pliant
