#pragma once
/// @file
/// Reading a whole text file with the errors every loader should give.

#include <pliant/common/errors.hpp>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace pliant {

/// The contents of the file at `path`. `what` names the kind of file in messages ("URDF file").
/// @throws std::invalid_argument when the path is a directory or the file cannot be read.
inline std::string read_text_file(const std::string& path, const char* what) {
  std::error_code ec;
  // std::ifstream opens a directory without complaint on Linux and then reads nothing
  if (std::filesystem::is_directory(path, ec)) throw_invalid("'", path, "' is a directory, not a ", what);
  std::ifstream in(path);
  if (!in) throw_invalid("cannot read ", what, " '", path, "'");
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw_invalid("error while reading ", what, " '", path, "'");
  return ss.str();
}

}  // namespace pliant
