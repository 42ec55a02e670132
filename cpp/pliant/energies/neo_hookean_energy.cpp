#include "neo_hookean_energy.hpp"

#include <pliant/common/errors.hpp>
#include <pliant/common/parallel.hpp>
#include <pliant/fem/neo_hookean.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

namespace pliant {

namespace {
std::shared_ptr<const TetMesh> non_null_mesh(std::shared_ptr<const TetMesh> mesh) {
  if (!mesh) throw_invalid("NeoHookeanEnergy: mesh is null");
  return mesh;
}
std::vector<Material> one_per_region(const std::shared_ptr<const TetMesh>& mesh, const Material& material) {
  return std::vector<Material>(static_cast<size_t>(non_null_mesh(mesh)->num_regions()), material);
}
}  // namespace

NeoHookeanEnergy::NeoHookeanEnergy(std::shared_ptr<const TetMesh> mesh, const Material& material)
    : NeoHookeanEnergy(mesh, one_per_region(mesh, material)) {}

NeoHookeanEnergy::NeoHookeanEnergy(std::shared_ptr<const TetMesh> mesh, const std::vector<Material>& materials)
    : mesh_(non_null_mesh(std::move(mesh))) {
  set_materials(materials);
  revision_ = 0;
  const auto& X = mesh_->rest_positions();
  const auto& T = mesh_->tets();
  shapes_.reserve(static_cast<size_t>(mesh_->num_tets()));
  for (Index e = 0; e < mesh_->num_tets(); ++e) {
    shapes_.emplace_back(X.row(T(e, 0)).transpose(), X.row(T(e, 1)).transpose(), X.row(T(e, 2)).transpose(),
                         X.row(T(e, 3)).transpose());
  }
}

Mat3 NeoHookeanEnergy::deformation_gradient(Index e, const VecX& x) const {
  const auto& T = mesh_->tets();
  return shapes_[static_cast<size_t>(e)].deformation_gradient(
      x.segment<3>(3 * T(e, 0)), x.segment<3>(3 * T(e, 1)), x.segment<3>(3 * T(e, 2)), x.segment<3>(3 * T(e, 3)));
}

double NeoHookeanEnergy::element_energy(Index e, const VecX& x, Vec12* grad, Mat12* hess,
                                        bool project_psd) const {
  const auto& s = shapes_[static_cast<size_t>(e)];
  const Mat3 F = deformation_gradient(e, x);
  const auto r = static_cast<size_t>(mesh_->element_regions()[e]);
  const double mu = mu_[r], lambda = lambda_[r];
  // J, ln J and F^-T once for the energy, the stress and the Hessian
  const double J = F.determinant();
  if (!(J > 0.0)) return std::numeric_limits<double>::infinity();
  const double ln_J = std::log(J);
  const double psi = neo_hookean_density(F, ln_J, mu, lambda);
  if (!std::isfinite(psi) || (grad == nullptr && hess == nullptr)) return s.volume * psi;
  const Mat3 G = F.inverse().transpose();
  if (grad != nullptr) {
    const Mat3 P = neo_hookean_stress(F, G, ln_J, mu, lambda);
    for (int a = 0; a < 4; ++a) grad->segment<3>(3 * a) = s.volume * P * s.grad.row(a).transpose();
  }
  if (hess != nullptr) {
    if (project_psd) {
      const Mat9x12 D = s.dF_dx();
      const Mat9 dP = pliant::project_psd(neo_hookean_stress_derivative(F, mu, lambda));
      *hess = s.volume * D.transpose() * dP * D;
    } else {
      // dP/dF = mu I + (mu - lambda ln J) G_il G_kj + lambda G_ij G_kl contracted with the shape
      // gradients n_a gives, with u_a = G n_a, the 3 x 3 blocks
      //   H_ab = V (mu (n_a . n_b) I + (mu - lambda ln J) u_b u_a^T + lambda u_a u_b^T)
      const double c = mu - lambda * ln_J;
      Eigen::Matrix<double, 3, 4> u;
      for (int a = 0; a < 4; ++a) u.col(a) = G * s.grad.row(a).transpose();
      for (int a = 0; a < 4; ++a)
        for (int b = a; b < 4; ++b) {
          Mat3 B = (c * s.volume) * u.col(b) * u.col(a).transpose() +
                   (lambda * s.volume) * u.col(a) * u.col(b).transpose();
          B.diagonal().array() += mu * s.volume * s.grad.row(a).dot(s.grad.row(b));
          hess->block<3, 3>(3 * a, 3 * b) = B;
          if (b != a) hess->block<3, 3>(3 * b, 3 * a) = B.transpose();
        }
    }
  }
  return s.volume * psi;
}

double NeoHookeanEnergy::value(const VecX& x) const {
  const Index n = mesh_->num_tets();
  // a sum per block, the blocks summed in order: the same bits on any number of threads
  std::vector<double> partial(static_cast<size_t>((n + kElementBlock - 1) / kElementBlock), 0.0);
  for_each_block(n, kElementBlock, [&](Index b, Index begin, Index end) {
    double E = 0.0;
    for (Index e = begin; e < end; ++e) E += element_energy(e, x, nullptr, nullptr, false);
    partial[static_cast<size_t>(b)] = E;
  });
  double E = 0.0;
  for (double p : partial) {
    if (!std::isfinite(p)) return std::numeric_limits<double>::infinity();
    E += p;
  }
  return E;
}

void NeoHookeanEnergy::add_gradient(const VecX& x, VecX& g) const {
  const auto& T = mesh_->tets();
  const Index n = mesh_->num_tets();
  // element gradients computed in parallel, a chunk at a time, then added in element order
  const Index chunk = std::min<Index>(n, 16 * kElementBlock);
  std::vector<Vec12> ge(static_cast<size_t>(chunk));
  std::vector<char> finite(static_cast<size_t>((chunk + kElementBlock - 1) / kElementBlock));
  for (Index start = 0; start < n; start += chunk) {
    const Index count = std::min(chunk, n - start);
    for_each_block(count, kElementBlock, [&](Index b, Index begin, Index end) {
      bool ok = true;
      for (Index i = begin; i < end; ++i)
        ok = std::isfinite(element_energy(start + i, x, &ge[static_cast<size_t>(i)], nullptr, false)) && ok;
      finite[static_cast<size_t>(b)] = ok;
    });
    for (Index b = 0; b < (count + kElementBlock - 1) / kElementBlock; ++b)
      if (!finite[static_cast<size_t>(b)]) {
        g.setConstant(std::numeric_limits<double>::quiet_NaN());
        return;
      }
    for (Index i = 0; i < count; ++i)
      for (int a = 0; a < 4; ++a) g.segment<3>(3 * T(start + i, a)) += ge[static_cast<size_t>(i)].segment<3>(3 * a);
  }
}

void NeoHookeanEnergy::declare_pattern(BlockAssembler& H) const {
  const auto& T = mesh_->tets();
  for (Index e = 0; e < mesh_->num_tets(); ++e) H.declare_clique(T.row(e).data(), 4);
}

void NeoHookeanEnergy::bind(const BlockAssembler& H) {
  const auto& T = mesh_->tets();
  slots_.resize(static_cast<size_t>(mesh_->num_tets()));
  slot_nodes_.resize(static_cast<size_t>(mesh_->num_tets()));
  for (Index e = 0; e < mesh_->num_tets(); ++e) {
    int k = 0;
    for (int p = 0; p < 4; ++p)
      for (int q = 0; q < 4; ++q) {
        // nodes of a tet are distinct, so a <= b keeps each unordered pair once
        const Index a = T(e, p), b = T(e, q);
        if (a > b) continue;
        slots_[static_cast<size_t>(e)][static_cast<size_t>(k)] = H.slot(a, b);
        slot_nodes_[static_cast<size_t>(e)][static_cast<size_t>(k)] = {p, q};
        ++k;
      }
  }
}

void NeoHookeanEnergy::add_hessian(const VecX& x, BlockAssembler& H, bool project_psd) const {
  if (slots_.size() != static_cast<size_t>(mesh_->num_tets()))
    throw std::logic_error("NeoHookeanEnergy::add_hessian before bind");
  // element Hessians computed in parallel, a chunk at a time, then added in element order
  const Index n = mesh_->num_tets();
  const Index chunk = std::min<Index>(n, 4 * kElementBlock);
  std::vector<Mat12> he(static_cast<size_t>(chunk));
  std::vector<char> finite(static_cast<size_t>(chunk));
  for (Index start = 0; start < n; start += chunk) {
    const Index count = std::min(chunk, n - start);
    for_each_block(count, kElementBlock, [&](Index, Index begin, Index end) {
      for (Index i = begin; i < end; ++i)
        finite[static_cast<size_t>(i)] =
            std::isfinite(element_energy(start + i, x, nullptr, &he[static_cast<size_t>(i)], project_psd));
    });
    for (Index i = 0; i < count; ++i) {
      if (!finite[static_cast<size_t>(i)]) continue;  // callers only assemble at admissible states
      const Index e = start + i;
      const auto& slots = slots_[static_cast<size_t>(e)];
      const auto& nodes = slot_nodes_[static_cast<size_t>(e)];
      for (size_t k = 0; k < 10; ++k)
        H.add(slots[k], he[static_cast<size_t>(i)].block<3, 3>(3 * nodes[k][0], 3 * nodes[k][1]));
    }
  }
}

void NeoHookeanEnergy::set_material(const Material& material) {
  set_materials(std::vector<Material>(static_cast<size_t>(mesh_->num_regions()), material));
}

void NeoHookeanEnergy::set_materials(const std::vector<Material>& materials) {
  PLIANT_CHECK_SIZE(static_cast<Index>(materials.size()), mesh_->num_regions(),
                    "NeoHookeanEnergy: number of materials (one per region of the mesh)");
  for (const Material& m : materials) m.validate();
  bool changed = materials_.size() != materials.size();
  for (size_t r = 0; r < materials.size() && !changed; ++r)
    changed = materials[r].youngs_modulus != materials_[r].youngs_modulus ||
              materials[r].poisson_ratio != materials_[r].poisson_ratio;
  if (changed) ++revision_;  // the density is not this term's: it leaves the Hessian alone
  materials_ = materials;
  mu_.clear();
  lambda_.clear();
  for (const Material& m : materials_) {
    mu_.push_back(m.mu());
    lambda_.push_back(m.lame_lambda());
  }
}

void NeoHookeanEnergy::add_lame_gradients(const VecX& x, MatX& g_mu, MatX& g_lambda) const {
  PLIANT_CHECK_SIZE(g_mu.rows(), x.size(), "NeoHookeanEnergy.add_lame_gradients: rows of g_mu");
  PLIANT_CHECK_SIZE(g_lambda.rows(), x.size(), "NeoHookeanEnergy.add_lame_gradients: rows of g_lambda");
  PLIANT_CHECK_SIZE(g_mu.cols(), mesh_->num_regions(), "NeoHookeanEnergy.add_lame_gradients: columns of g_mu");
  PLIANT_CHECK_SIZE(g_lambda.cols(), mesh_->num_regions(), "NeoHookeanEnergy.add_lame_gradients: columns of g_lambda");
  const auto& T = mesh_->tets();
  for (Index e = 0; e < mesh_->num_tets(); ++e) {
    const auto& s = shapes_[static_cast<size_t>(e)];
    const Mat3 F = deformation_gradient(e, x);
    const double J = F.determinant();
    if (!(J > 0.0)) {
      g_mu.setConstant(std::numeric_limits<double>::quiet_NaN());
      g_lambda.setConstant(std::numeric_limits<double>::quiet_NaN());
      return;
    }
    // P = mu (F - F^-T) + lambda ln J F^-T: the parts of neo_hookean_stress per unit mu and lambda
    const Mat3 G = F.inverse().transpose();
    const Mat3 P_mu = F - G, P_lambda = std::log(J) * G;
    const Index r = mesh_->element_regions()[e];
    for (int a = 0; a < 4; ++a) {
      const Vec3 n = s.volume * s.grad.row(a).transpose();
      g_mu.col(r).segment<3>(3 * T(e, a)) += P_mu * n;
      g_lambda.col(r).segment<3>(3 * T(e, a)) += P_lambda * n;
    }
  }
}

bool NeoHookeanEnergy::is_admissible(const VecX& x, std::string* why) const {
  for (Index e = 0; e < mesh_->num_tets(); ++e) {
    const double J = deformation_gradient(e, x).determinant();
    if (!(J > 0.0)) {
      if (why != nullptr) *why = detail::concat("element ", e, " is inverted (J = ", J, ")");
      return false;
    }
  }
  return true;
}

VecX NeoHookeanEnergy::volume_ratios(const VecX& x) const {
  VecX J(mesh_->num_tets());
  for (Index e = 0; e < mesh_->num_tets(); ++e) J[e] = deformation_gradient(e, x).determinant();
  return J;
}

MatX NeoHookeanEnergy::stresses(const VecX& x) const {
  MatX P(mesh_->num_tets(), 9);
  for (Index e = 0; e < mesh_->num_tets(); ++e) {
    const Mat3 F = deformation_gradient(e, x);
    const auto r = static_cast<size_t>(mesh_->element_regions()[e]);
    const Mat3 Pe = F.determinant() > 0 ? neo_hookean_stress(F, mu_[r], lambda_[r])
                                        : Mat3::Constant(std::numeric_limits<double>::quiet_NaN());
    P.row(e) = Eigen::Map<const Eigen::Matrix<double, 1, 9>>(Pe.data());
  }
  return P;
}

}  // namespace pliant
