#include <pliant/fem/material.hpp>
#include <pliant/fem/neo_hookean.hpp>

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <random>

namespace pliant {
namespace {

constexpr double kMu = 1.9e4, kLambda = 2.9e4;

Mat3 random_F(unsigned seed, double amplitude = 0.3) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-amplitude, amplitude);
  Mat3 F = Mat3::Identity();
  for (int i = 0; i < 9; ++i) F.data()[i] += u(rng);
  return F;
}

TEST(NeoHookean, MaterialConversionMatchesLinearElasticity) {
  Material m{50e3, 0.3, 40.0};
  EXPECT_NEAR(m.mu(), 50e3 / 2.6, 1e-9);
  EXPECT_NEAR(m.lame_lambda(), 50e3 * 0.3 / (1.3 * 0.4), 1e-9);
  EXPECT_THROW((Material{-1, 0.3, 1}).validate(), std::invalid_argument);
  EXPECT_THROW((Material{1, 0.5, 1}).validate(), std::invalid_argument);
  EXPECT_THROW((Material{1, 0.3, -1}).validate(), std::invalid_argument);
}

TEST(NeoHookean, LameDerivativesInPoissonsRatioMatchCentralDifferences) {
  for (double nu : {-0.3, 0.0, 0.3, 0.45}) {
    const Material m{50e3, nu, 40.0};
    const double h = 1e-6;
    const Material mp{50e3, nu + h, 40.0}, mm{50e3, nu - h, 40.0};
    EXPECT_NEAR(m.dmu_dnu(), (mp.mu() - mm.mu()) / (2 * h), 1e-6 * std::abs(m.dmu_dnu())) << nu;
    EXPECT_NEAR(m.dlambda_dnu(), (mp.lame_lambda() - mm.lame_lambda()) / (2 * h), 1e-6 * std::abs(m.dlambda_dnu()))
        << nu;
  }
}

TEST(NeoHookean, RestStateIsStressFree) {
  EXPECT_NEAR(neo_hookean_density(Mat3::Identity(), kMu, kLambda), 0.0, 1e-12);
  EXPECT_LT(neo_hookean_stress(Mat3::Identity(), kMu, kLambda).norm(), 1e-10);
}

TEST(NeoHookean, TangentAtRestIsLinearElasticity) {
  const Mat9 D = neo_hookean_stress_derivative(Mat3::Identity(), kMu, kLambda);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k)
        for (int l = 0; l < 3; ++l) {
          const double c = kMu * ((i == k) * (j == l) + (i == l) * (j == k)) + kLambda * (i == j) * (k == l);
          EXPECT_NEAR(D(i + 3 * j, k + 3 * l), c, 1e-9);
        }
}

TEST(NeoHookean, UniformDilationStressMatchesFormula) {
  for (double s : {0.8, 1.0, 1.1, 1.5}) {
    const Mat3 P = neo_hookean_stress(s * Mat3::Identity(), kMu, kLambda);
    const double p = kMu * (s - 1.0 / s) + kLambda * 3.0 * std::log(s) / s;
    EXPECT_TRUE(P.isApprox(p * Mat3::Identity(), 1e-12) || std::abs(p) < 1e-9) << "s = " << s;
    const double psi = 0.5 * kMu * (3 * s * s - 3) - kMu * 3 * std::log(s) + 0.5 * kLambda * 9 * std::log(s) * std::log(s);
    EXPECT_NEAR(neo_hookean_density(s * Mat3::Identity(), kMu, kLambda), psi, 1e-9 * std::max(1.0, psi));
  }
}

TEST(NeoHookean, StressIsDerivativeOfDensity) {
  const double h = 1e-6;
  for (unsigned seed = 0; seed < 10; ++seed) {
    const Mat3 F = random_F(seed);
    const Mat3 P = neo_hookean_stress(F, kMu, kLambda);
    Mat3 fd;
    for (int k = 0; k < 9; ++k) {
      Mat3 Fp = F, Fm = F;
      Fp.data()[k] += h;
      Fm.data()[k] -= h;
      fd.data()[k] = (neo_hookean_density(Fp, kMu, kLambda) - neo_hookean_density(Fm, kMu, kLambda)) / (2 * h);
    }
    EXPECT_LT((P - fd).norm() / P.norm(), 1e-7) << "seed " << seed;
  }
}

TEST(NeoHookean, StressDerivativeIsDerivativeOfStress) {
  const double h = 1e-6;
  for (unsigned seed = 0; seed < 10; ++seed) {
    const Mat3 F = random_F(seed + 100);
    const Mat9 D = neo_hookean_stress_derivative(F, kMu, kLambda);
    EXPECT_LT((D - D.transpose()).norm(), 1e-9 * D.norm());
    Mat9 fd;
    for (int k = 0; k < 9; ++k) {
      Mat3 Fp = F, Fm = F;
      Fp.data()[k] += h;
      Fm.data()[k] -= h;
      const Mat3 dP = (neo_hookean_stress(Fp, kMu, kLambda) - neo_hookean_stress(Fm, kMu, kLambda)) / (2 * h);
      fd.col(k) = Eigen::Map<const Eigen::Matrix<double, 9, 1>>(dP.data());
    }
    EXPECT_LT((D - fd).norm() / D.norm(), 1e-7) << "seed " << seed;
  }
}

TEST(NeoHookean, InvertedHasInfiniteEnergy) {
  Mat3 F = Mat3::Identity();
  F(2, 2) = -0.5;
  EXPECT_TRUE(std::isinf(neo_hookean_density(F, kMu, kLambda)));
  F(2, 2) = 0.0;
  EXPECT_TRUE(std::isinf(neo_hookean_density(F, kMu, kLambda)));
}

TEST(NeoHookean, ProjectionClampsNegativeEigenvaluesOnly) {
  // a strongly compressed state has an indefinite tangent
  Mat3 F = Mat3::Identity();
  F(0, 0) = 0.2;
  F(1, 1) = 2.5;
  const Mat9 D = neo_hookean_stress_derivative(F, kMu, kLambda);
  Eigen::SelfAdjointEigenSolver<Mat9> before(D);
  ASSERT_LT(before.eigenvalues().minCoeff(), 0.0);
  const Mat9 P = project_psd(D);
  Eigen::SelfAdjointEigenSolver<Mat9> after(P);
  EXPECT_GE(after.eigenvalues().minCoeff(), -1e-9 * D.norm());
  const Mat9 pd = neo_hookean_stress_derivative(Mat3::Identity(), kMu, kLambda);
  EXPECT_TRUE(project_psd(pd).isApprox(pd));
}

}  // namespace
}  // namespace pliant
