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
/// document that fails to parse, no root link or several, a cycle, an unsupported joint type
/// (floating, planar), a revolute or prismatic joint without lower/upper limits.
RobotModel load_urdf_string(const std::string& xml, const std::string& source = "<string>");

/// Same, reading the file. @throws std::invalid_argument when the file cannot be read.
RobotModel load_urdf_file(const std::string& path);

}  // namespace pliant
