#pragma once
/// @file
/// Assembly of a symmetric 3n x 3n matrix made of 3 x 3 node blocks into a sparsity pattern that
/// is computed once; later assemblies only refill values. Only the upper triangle is stored
/// (the form CHOLMOD takes with stype = 1).

#include <pliant/common/types.hpp>

#include <array>
#include <utility>
#include <vector>

namespace pliant {

/// Where the 3 columns of one node block (a, b), a <= b, start in the value array.
struct BlockSlot {
  std::array<int, 3> column_start{{-1, -1, -1}};
  bool diagonal = false;
};

/// Collects node pairs, then freezes them into a pattern.
class BlockAssembler {
 public:
  /// @param[in] num_nodes n; the matrix is 3n x 3n.
  explicit BlockAssembler(Index num_nodes);

  /// Declare that block (a, b) may be non-zero (either order). Only before finalize().
  void declare_block(Index a, Index b);
  /// Declare all pairs among the given nodes.
  void declare_clique(const Index* nodes, int count);
  /// Build the pattern (diagonal blocks are always present). Idempotent.
  void finalize();
  bool finalized() const { return finalized_; }

  /// Slot of block (a, b) for fast accumulation. @pre finalized, a <= b, block declared.
  BlockSlot slot(Index a, Index b) const;

  /// Zero all values, keeping the pattern.
  void set_zero();
  /// Add B to block (a, b), a <= b (for a == b only the upper triangle of B is used).
  void add(const BlockSlot& slot, const Mat3& B) {
    double* v = matrix_.valuePtr();
    if (slot.diagonal) {
      for (int k = 0; k < 3; ++k)
        for (int i = 0; i <= k; ++i) v[slot.column_start[k] + i] += B(i, k);
    } else {
      for (int k = 0; k < 3; ++k)
        for (int i = 0; i < 3; ++i) v[slot.column_start[k] + i] += B(i, k);
    }
  }
  /// Add s to the diagonal entries of block (a, a).
  void add_diagonal(const BlockSlot& slot, double s) {
    double* v = matrix_.valuePtr();
    for (int k = 0; k < 3; ++k) v[slot.column_start[k] + k] += s;
  }

  Index num_nodes() const { return num_nodes_; }
  /// The assembled upper triangle, 3n x 3n, compressed column storage.
  const SparseMatrix& matrix() const { return matrix_; }
  SparseMatrix& matrix() { return matrix_; }
  /// Index in the value array of entry (row, col), row <= col; -1 when outside the pattern.
  int value_index(int row, int col) const;

 private:
  Index num_nodes_;
  bool finalized_ = false;
  std::vector<std::pair<Index, Index>> pending_;
  std::vector<std::vector<Index>> node_rows_;  // per node b: sorted nodes a <= b of its blocks
  SparseMatrix matrix_;
};

}  // namespace pliant
