#pragma once
// Counts heap allocations of the test binary: every operator new, and every malloc/calloc/realloc
// made by code linked into it (ld --wrap). Counting is off unless an AllocationCounter is alive.

#include <cstdint>

namespace pliant::testing {

/// Counts allocations (of any thread) between construction and count().
class AllocationCounter {
 public:
  AllocationCounter();
  ~AllocationCounter();
  AllocationCounter(const AllocationCounter&) = delete;
  AllocationCounter& operator=(const AllocationCounter&) = delete;
  std::uint64_t count() const;
};

}  // namespace pliant::testing
