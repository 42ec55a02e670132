#include "surface_mesh.hpp"

#include <pliant/common/errors.hpp>

#include <assimp/Importer.hpp>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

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

}  // namespace

SurfaceMesh load_surface_mesh(const std::string& path) {
  Assimp::Importer importer;
  const aiScene* scene = importer.ReadFile(
      path, aiProcess_Triangulate | aiProcess_JoinIdenticalVertices | aiProcess_SortByPType);
  if (scene == nullptr || scene->mRootNode == nullptr)
    throw_invalid("load_surface_mesh: cannot read '", path, "': ", importer.GetErrorString());
  std::vector<Vec3> verts;
  std::vector<Eigen::Matrix<Index, 3, 1>> faces;
  collect(scene, scene->mRootNode, aiMatrix4x4(), verts, faces);
  if (faces.empty()) throw_invalid("load_surface_mesh: '", path, "' contains no triangles");
  SurfaceMesh out;
  out.vertices.resize(static_cast<Index>(verts.size()), 3);
  for (size_t i = 0; i < verts.size(); ++i) out.vertices.row(static_cast<Index>(i)) = verts[i].transpose();
  out.faces.resize(static_cast<Index>(faces.size()), 3);
  for (size_t i = 0; i < faces.size(); ++i) out.faces.row(static_cast<Index>(i)) = faces[i].transpose();
  return out;
}

}  // namespace pliant
