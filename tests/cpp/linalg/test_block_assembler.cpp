#include "common/derivative_checks.hpp"

#include <pliant/linalg/block_assembler.hpp>

#include <random>

namespace pliant {
namespace {

TEST(BlockAssembler, AccumulatesBlocksLikeADenseMatrix) {
  const Index n = 6;
  BlockAssembler H(n);
  const std::vector<std::pair<Index, Index>> blocks{{0, 1}, {1, 0}, {2, 5}, {3, 3}, {4, 1}};
  for (auto [a, b] : blocks) H.declare_block(a, b);
  H.finalize();
  MatX dense = MatX::Zero(3 * n, 3 * n);
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int rep = 0; rep < 2; ++rep)
    for (auto [a, b] : blocks) {
      Mat3 B;
      for (int i = 0; i < 9; ++i) B.data()[i] = u(rng);
      if (a == b) B = (B + B.transpose()).eval();
      const Index lo = std::min(a, b), hi = std::max(a, b);
      const Mat3 Bu = (a <= b) ? B : Mat3(B.transpose());
      H.add(H.slot(lo, hi), Bu);
      dense.block<3, 3>(3 * lo, 3 * hi) += Bu;
      if (lo != hi) dense.block<3, 3>(3 * hi, 3 * lo) += Bu.transpose();
    }
  H.add_diagonal(H.slot(2, 2), 4.0);
  dense.block<3, 3>(6, 6) += 4.0 * Mat3::Identity();
  EXPECT_LT((testing::dense_symmetric(H.matrix()) - dense).norm(), 1e-14);
  // diagonal blocks always exist; undeclared off-diagonal ones do not
  EXPECT_NO_THROW(H.slot(5, 5));
  EXPECT_THROW(H.slot(0, 5), std::out_of_range);
  EXPECT_EQ(H.value_index(0, 17), -1);
  EXPECT_GE(H.value_index(6, 17), 0);
}

TEST(BlockAssembler, RejectsOutOfRangeAndLateDeclarations) {
  BlockAssembler H(3);
  EXPECT_THROW(H.declare_block(0, 3), std::out_of_range);
  H.finalize();
  EXPECT_THROW(H.declare_block(0, 1), std::logic_error);
}

}  // namespace
}  // namespace pliant
