#include "surface_mesh.hpp"

#include <pliant/common/errors.hpp>

#include <assimp/Importer.hpp>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace pliant {
namespace {

void collect(const aiScene* scene, const aiNode* node, const aiMatrix4x4& parent, std::vector<Vec3>& verts,
             std::vector<Eigen::Matrix<Index, 3, 1>>& faces) {
  const aiMatrix4x4 T = parent * node->mTransformation;
  for (unsigned m = 0; m < node->mNumMeshes; ++m) {
    const aiMesh* mesh = scene->mMeshes[node->mMeshes[m]];
    const Index base = static_cast<Index>(verts.size());
    for (unsigned v = 0; v < mesh->mNumVertices; ++v) {
      const aiVector3D p = T * mesh->mVertices[v];
      verts.emplace_back(p.x, p.y, p.z);
    }
    for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
      const aiFace& face = mesh->mFaces[f];
      if (face.mNumIndices != 3) continue;  // points and lines left after triangulation
      faces.emplace_back(base + face.mIndices[0], base + face.mIndices[1], base + face.mIndices[2]);
    }
  }
  for (unsigned c = 0; c < node->mNumChildren; ++c) collect(scene, node->mChildren[c], T, verts, faces);
}

// assimp reads what it can of a truncated STL: check the file's own size rules first. A binary STL
// is an 80-byte header, a triangle count n and n 50-byte records; an ASCII one ends with endsolid.
void check_stl_complete(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return;  // assimp reports unreadable files itself
  const auto size = static_cast<long long>(in.tellg());
  std::string head(static_cast<size_t>(std::min<long long>(size, 84)), '\0');
  in.seekg(0);
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  long long declared = -1;
  if (size >= 84) {
    std::uint32_t n = 0;
    std::memcpy(&n, head.data() + 80, 4);
    declared = 84 + 50LL * n;
    if (declared == size) return;  // binary and complete (even one whose header says "solid")
  }
  const auto first = head.find_first_not_of(" \t\r\n");
  if (first == std::string::npos || head.compare(first, 5, "solid") != 0) {
    throw_invalid("load_surface_mesh: '", path, "' is a binary STL of ", size, " bytes, but its header declares ",
                  size >= 84 ? (declared - 84) / 50 : 0, " triangles (", declared, " bytes): truncated or corrupt");
  }
  const long long tail = std::min<long long>(size, 4096);
  std::string end(static_cast<size_t>(tail), '\0');
  in.seekg(size - tail);
  in.read(end.data(), static_cast<std::streamsize>(tail));
  if (end.find("endsolid") == std::string::npos)
    throw_invalid("load_surface_mesh: '", path, "' is an ASCII STL without its closing 'endsolid': truncated?");
}

// assimp also drops what it cannot read of an OBJ (a face cut to two vertices, a vertex to two
// coordinates), so a file cut short loads as a smaller mesh: check each vertex and face record.
void check_obj_records(const std::string& path) {
  std::ifstream in(path);
  if (!in) return;  // assimp reports unreadable files itself
  std::string line;
  for (long number = 1; std::getline(in, line); ++number) {
    std::istringstream words(line);
    std::string kind;
    if (!(words >> kind) || (kind != "v" && kind != "f")) continue;
    std::vector<std::string> items;
    for (std::string w; words >> w && w[0] != '#';) items.push_back(w);
    if (kind == "v") {
      bool numbers = items.size() >= 3;
      for (size_t i = 0; numbers && i < 3; ++i) {
        char* end = nullptr;
        std::strtod(items[i].c_str(), &end);
        numbers = end != items[i].c_str() && *end == '\0';
      }
      if (!numbers)
        throw_invalid("load_surface_mesh: '", path, "' line ", number, ": a vertex needs three coordinates, got '",
                      line, "' (truncated?)");
    } else if (items.size() < 3) {
      throw_invalid("load_surface_mesh: '", path, "' line ", number, ": a face needs at least three vertices, got ",
                    items.size(), " (truncated?)");
    }
  }
}

}  // namespace

SurfaceMesh load_surface_mesh(const std::string& path) {
  {
    std::string ext = path.size() >= 4 ? path.substr(path.size() - 4) : "";
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
    if (ext == ".stl") check_stl_complete(path);
    if (ext == ".obj") check_obj_records(path);
  }
  Assimp::Importer importer;
  const aiScene* scene = importer.ReadFile(
      path, aiProcess_Triangulate | aiProcess_JoinIdenticalVertices | aiProcess_SortByPType);
  if (scene == nullptr || scene->mRootNode == nullptr)
    throw_invalid("load_surface_mesh: cannot read '", path, "': ", importer.GetErrorString());
  std::vector<Vec3> verts;
  std::vector<Eigen::Matrix<Index, 3, 1>> faces;
  // assimp turns COLLADA files to its own y-up convention (a Z_UP file comes back rotated by
  // -90 degrees about x). URDF link frames are z-up: turn back, so a Z_UP file keeps its own
  // coordinates and a Y_UP file has its y axis along z, as ROS tools draw them
  aiMatrix4x4 root;
  std::string ext = path.size() >= 4 ? path.substr(path.size() - 4) : "";
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  if (ext == ".dae") aiMatrix4x4::RotationX(static_cast<ai_real>(M_PI / 2), root);
  collect(scene, scene->mRootNode, root, verts, faces);
  if (faces.empty()) throw_invalid("load_surface_mesh: '", path, "' contains no triangles");
  for (size_t i = 0; i < verts.size(); ++i)
    if (!verts[i].allFinite())
      throw_invalid("load_surface_mesh: '", path, "': vertex ", i, " has a coordinate that is not finite");
  SurfaceMesh out;
  out.vertices.resize(static_cast<Index>(verts.size()), 3);
  for (size_t i = 0; i < verts.size(); ++i) out.vertices.row(static_cast<Index>(i)) = verts[i].transpose();
  out.faces.resize(static_cast<Index>(faces.size()), 3);
  for (size_t i = 0; i < faces.size(); ++i) out.faces.row(static_cast<Index>(i)) = faces[i].transpose();
  return out;
}

}  // namespace pliant

namespace pliant {

VecX winding_numbers(ConstRef<MatX3> vertices, ConstRef<MatX3i> faces, ConstRef<MatX3> points) {
  const Index nv = vertices.rows();
  if (faces.size() > 0 && (faces.minCoeff() < 0 || faces.maxCoeff() >= nv))
    throw_invalid("winding_numbers: face indices must be in [0, ", nv, ")");
  VecX w = VecX::Zero(points.rows());
  for (Index p = 0; p < points.rows(); ++p) {
    const Vec3 q = points.row(p).transpose();
    double sum = 0.0;
    for (Index f = 0; f < faces.rows(); ++f) {
      const Vec3 a = vertices.row(faces(f, 0)).transpose() - q;
      const Vec3 b = vertices.row(faces(f, 1)).transpose() - q;
      const Vec3 c = vertices.row(faces(f, 2)).transpose() - q;
      const double la = a.norm(), lb = b.norm(), lc = c.norm();
      // Van Oosterom and Strackee: tan(Omega / 2) = a.(b x c) / (la lb lc + (a.b) lc + (b.c) la + (c.a) lb)
      const double num = a.dot(b.cross(c));
      const double den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
      sum += std::atan2(num, den);
    }
    w[p] = sum / (2.0 * M_PI);
  }
  return w;
}

}  // namespace pliant
