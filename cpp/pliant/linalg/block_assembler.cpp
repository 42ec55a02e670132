#include "block_assembler.hpp"

#include <pliant/common/errors.hpp>

#include <algorithm>
#include <limits>
#include <stdexcept>

namespace pliant {

BlockAssembler::BlockAssembler(Index num_nodes) : num_nodes_(num_nodes) {
  if (num_nodes < 1) throw_invalid("BlockAssembler: num_nodes must be >= 1, got ", num_nodes);
}

void BlockAssembler::declare_block(Index a, Index b) {
  if (finalized_) throw std::logic_error("BlockAssembler: declare_block after finalize");
  if (a < 0 || b < 0 || a >= num_nodes_ || b >= num_nodes_)
    throw_out_of_range("BlockAssembler: block (", a, ", ", b, ") outside [0, ", num_nodes_, ")");
  pending_.emplace_back(std::min(a, b), std::max(a, b));
}

void BlockAssembler::declare_clique(const Index* nodes, int count) {
  for (int i = 0; i < count; ++i)
    for (int j = i; j < count; ++j) declare_block(nodes[i], nodes[j]);
}

void BlockAssembler::finalize() {
  if (finalized_) return;
  node_rows_.assign(static_cast<size_t>(num_nodes_), {});
  for (Index b = 0; b < num_nodes_; ++b) node_rows_[static_cast<size_t>(b)].push_back(b);
  for (const auto& [a, b] : pending_) node_rows_[static_cast<size_t>(b)].push_back(a);
  pending_.clear();
  pending_.shrink_to_fit();
  Index nnz = 0;
  for (auto& rows : node_rows_) {
    std::sort(rows.begin(), rows.end());
    rows.erase(std::unique(rows.begin(), rows.end()), rows.end());
    nnz += 9 * static_cast<Index>(rows.size()) - 3;  // diagonal block keeps 6 of 9
  }
  const Index n = 3 * num_nodes_;
  if (nnz > std::numeric_limits<int>::max())
    throw_invalid("BlockAssembler: pattern with ", nnz, " entries exceeds 32-bit indexing");
  matrix_.resize(static_cast<int>(n), static_cast<int>(n));
  matrix_.resizeNonZeros(static_cast<int>(nnz));
  int* outer = matrix_.outerIndexPtr();
  int* inner = matrix_.innerIndexPtr();
  int pos = 0;
  for (Index b = 0; b < num_nodes_; ++b) {
    const auto& rows = node_rows_[static_cast<size_t>(b)];
    for (int k = 0; k < 3; ++k) {
      outer[3 * b + k] = pos;
      for (Index a : rows) {
        const int last = (a == b) ? k : 2;
        for (int i = 0; i <= last; ++i) inner[pos++] = static_cast<int>(3 * a + i);
      }
    }
  }
  outer[n] = pos;
  std::fill(matrix_.valuePtr(), matrix_.valuePtr() + nnz, 0.0);
  finalized_ = true;
}

BlockSlot BlockAssembler::slot(Index a, Index b) const {
  if (!finalized_) throw std::logic_error("BlockAssembler: slot before finalize");
  if (a > b) std::swap(a, b);
  const auto& rows = node_rows_[static_cast<size_t>(b)];
  auto it = std::lower_bound(rows.begin(), rows.end(), a);
  if (it == rows.end() || *it != a)
    throw_out_of_range("BlockAssembler: block (", a, ", ", b, ") was not declared");
  // entries before block a in each column of node b: 3 per earlier node
  const int before = static_cast<int>(it - rows.begin()) * 3;
  BlockSlot s;
  s.diagonal = (a == b);
  for (int k = 0; k < 3; ++k) s.column_start[k] = matrix_.outerIndexPtr()[3 * b + k] + before;
  return s;
}

void BlockAssembler::set_zero() {
  std::fill(matrix_.valuePtr(), matrix_.valuePtr() + matrix_.nonZeros(), 0.0);
}

int BlockAssembler::value_index(int row, int col) const {
  const int* outer = matrix_.outerIndexPtr();
  const int* inner = matrix_.innerIndexPtr();
  const int* first = inner + outer[col];
  const int* last = inner + outer[col + 1];
  const int* it = std::lower_bound(first, last, row);
  return (it != last && *it == row) ? static_cast<int>(it - inner) : -1;
}

}  // namespace pliant
