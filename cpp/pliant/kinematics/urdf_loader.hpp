#pragma once
/// @file
/// Robot models from URDF, through urdfdom.

#include <pliant/kinematics/robot_model.hpp>

#include <string>

namespace pliant {

/// Build a RobotModel from URDF text. Supports revolute, continuous, prismatic and fixed joints,
/// mimic joints, position/velocity/effort limits and box/cylinder/sphere/mesh visuals.
/// @param[in] xml the URDF document. @param[in] source name used in messages (a file name).
/// @throws std::invalid_argument naming the line (XML errors) or the joint/link at fault: a
/// document that fails to parse, no link, no root link or several, a cycle (also one apart from
/// the root's tree), an unsupported joint type (floating, planar), a revolute or prismatic joint
/// without <limit> (its lower and upper default to 0, as the URDF spec says), a mimic of an
/// unknown or fixed joint, mimic joints that follow each other in a cycle. A mimic of a mimic
/// is resolved to the coordinate joint at the end of the chain, whatever the document order.
RobotModel load_urdf_string(const std::string& xml, const std::string& source = "<string>");

/// Same, reading the file. @throws std::invalid_argument when the file cannot be read or the
/// path is a directory.
RobotModel load_urdf_file(const std::string& path);

}  // namespace pliant
