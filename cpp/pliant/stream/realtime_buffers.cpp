#include <pliant/stream/realtime_buffers.hpp>

#include <algorithm>
#include <cmath>

namespace pliant {

int DurationHistogram::bin_of(std::uint64_t ns) noexcept {
  if (ns < static_cast<std::uint64_t>(kSub)) return static_cast<int>(ns);
  const int e = 63 - __builtin_clzll(ns);  // floor(log2 ns) >= kSubBits
  const int sub = static_cast<int>((ns >> (e - kSubBits)) & (kSub - 1));
  return (e - kSubBits + 1) * kSub + sub;
}

double DurationHistogram::bin_mid(int bin) noexcept {
  if (bin < kSub) return static_cast<double>(bin);
  const int e = bin / kSub + kSubBits - 1;
  const int sub = bin % kSub;
  const double width = std::ldexp(1.0, e - kSubBits);
  const double low = (kSub + sub) * width;
  return low + 0.5 * width;
}

void DurationHistogram::record(std::int64_t ns) noexcept {
  const std::uint64_t v = ns > 0 ? static_cast<std::uint64_t>(ns) : 0;
  bins_[bin_of(v)].fetch_add(1, std::memory_order_relaxed);
  count_.fetch_add(1, std::memory_order_relaxed);
  // single writer: load + store is enough, readers only need an eventually consistent value
  if (static_cast<std::int64_t>(v) > max_ns_.load(std::memory_order_relaxed))
    max_ns_.store(static_cast<std::int64_t>(v), std::memory_order_relaxed);
  sum_s_.store(sum_s_.load(std::memory_order_relaxed) + static_cast<double>(v) * 1e-9, std::memory_order_relaxed);
}

double DurationHistogram::quantile(double p) const noexcept {
  std::uint64_t total = 0;
  for (const auto& b : bins_) total += b.load(std::memory_order_relaxed);
  if (total == 0) return 0.0;
  p = std::clamp(p, 0.0, 1.0);
  // rank of the quantile among 1..total
  const auto rank = std::max<std::uint64_t>(1, static_cast<std::uint64_t>(std::ceil(p * static_cast<double>(total))));
  std::uint64_t seen = 0;
  for (int i = 0; i < kBins; ++i) {
    seen += bins_[i].load(std::memory_order_relaxed);
    if (seen >= rank) return std::min(bin_mid(i) * 1e-9, max());
  }
  return max();
}

double DurationHistogram::mean() const noexcept {
  const std::uint64_t n = count();
  return n == 0 ? 0.0 : sum_s_.load(std::memory_order_relaxed) / static_cast<double>(n);
}

void DurationHistogram::clear() noexcept {
  for (auto& b : bins_) b.store(0, std::memory_order_relaxed);
  count_.store(0, std::memory_order_relaxed);
  max_ns_.store(0, std::memory_order_relaxed);
  sum_s_.store(0.0, std::memory_order_relaxed);
}

}  // namespace pliant
