// Private to the library: work split over threads in contiguous shares.
#pragma once

#include <algorithm>
#include <cstddef>
#include <thread>
#include <vector>

namespace armcal::internal {

// Calls work(begin, end) for `threads` contiguous shares of [0, size), each
// on a thread of its own (the first share on the calling thread); threads ≤ 0:
// one per core. Shares are fixed by size and threads alone, so work that
// depends only on its indices gives the same results on any number.
template <typename Work>
void ForEachShare(size_t size, int threads, const Work& work) {
  if (size == 0) return;
  const size_t cores = std::max(1u, std::thread::hardware_concurrency());
  const size_t n = std::min(size, threads > 0 ? static_cast<size_t>(threads) : cores);
  std::vector<std::thread> helpers;
  for (size_t t = 1; t < n; ++t) helpers.emplace_back(work, t * size / n, (t + 1) * size / n);
  work(size_t{0}, size / n);
  for (std::thread& helper : helpers) helper.join();
}

}  // namespace armcal::internal
