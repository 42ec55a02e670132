#pragma once
/// @file
/// Lock-free hand-off between the real-time socket thread and everyone else: a triple buffer
/// for "latest value" data (targets in, snapshots out), a single-producer ring for events, and
/// a log-linear histogram for latencies. None of them allocates, locks or throws on the
/// real-time side.

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <type_traits>

namespace pliant {

/// Latest-value channel for one writer and one reader; neither side ever waits. The writer fills
/// back() and publish()es it; the reader calls update() and then reads front(), which stays valid
/// and unchanged until its next update().
template <typename T>
class TripleBuffer {
  static_assert(std::is_trivially_copyable_v<T>, "TripleBuffer holds plain data");

 public:
  /// Writer side: the slot to fill next.
  T& back() noexcept { return slots_[back_]; }
  /// Writer side: make back() the latest value.
  void publish() noexcept { back_ = middle_.exchange(static_cast<std::uint8_t>(back_ | kDirty), std::memory_order_acq_rel) & kIndex; }
  /// Writer side: copy value in and publish it.
  void write(const T& value) noexcept {
    back() = value;
    publish();
  }
  /// Reader side: take the latest published value, if there is a newer one. True if front() changed.
  bool update() noexcept {
    if ((middle_.load(std::memory_order_relaxed) & kDirty) == 0) return false;
    front_ = middle_.exchange(front_, std::memory_order_acq_rel) & kIndex;
    return true;
  }
  /// Reader side: the value taken by the last update() (a default T before the first one).
  const T& front() const noexcept { return slots_[front_]; }

 private:
  static constexpr std::uint8_t kIndex = 3, kDirty = 4;
  T slots_[3] = {};
  std::atomic<std::uint8_t> middle_{1};
  std::uint8_t back_ = 0;   // writer-owned
  std::uint8_t front_ = 2;  // reader-owned
};

/// Bounded FIFO for one producer and one consumer thread; push fails (never waits) when full.
template <typename T, std::size_t N>
class SpscRing {
  static_assert(std::is_trivially_copyable_v<T>, "SpscRing holds plain data");

 public:
  bool push(const T& value) noexcept {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    if (head - tail_.load(std::memory_order_acquire) >= N) return false;
    items_[head % N] = value;
    head_.store(head + 1, std::memory_order_release);
    return true;
  }
  bool pop(T& value) noexcept {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    if (tail == head_.load(std::memory_order_acquire)) return false;
    value = items_[tail % N];
    tail_.store(tail + 1, std::memory_order_release);
    return true;
  }
  bool empty() const noexcept {
    return tail_.load(std::memory_order_acquire) == head_.load(std::memory_order_acquire);
  }

 private:
  T items_[N] = {};
  std::atomic<std::size_t> head_{0}, tail_{0};
};

/// Histogram of durations with about 1.6 % resolution from 1 ns to hours: exact below 32 ns,
/// then 32 bins per power of two. One writer (record) and any number of readers.
class DurationHistogram {
 public:
  /// Record one duration (ns; negative values count as 0).
  void record(std::int64_t ns) noexcept;
  /// Number of recorded durations.
  std::uint64_t count() const noexcept { return count_.load(std::memory_order_relaxed); }
  /// The p-quantile (p in [0, 1]) in seconds, the midpoint of its bin; 0 when empty.
  double quantile(double p) const noexcept;
  /// Largest recorded duration (s).
  double max() const noexcept { return static_cast<double>(max_ns_.load(std::memory_order_relaxed)) * 1e-9; }
  /// Mean (s).
  double mean() const noexcept;
  /// Forget everything. Not concurrent with record().
  void clear() noexcept;

 private:
  static constexpr int kSubBits = 5, kSub = 1 << kSubBits;
  static constexpr int kBins = (64 - kSubBits + 1) * kSub;
  static int bin_of(std::uint64_t ns) noexcept;
  static double bin_mid(int bin) noexcept;

  std::atomic<std::uint64_t> bins_[kBins] = {};
  std::atomic<std::uint64_t> count_{0};
  std::atomic<std::int64_t> max_ns_{0};
  std::atomic<double> sum_s_{0.0};
};

}  // namespace pliant
