// Private to the library: the one parallel loop its evaluations use.
#pragma once

#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

namespace armcal::internal {

// Calls work(c) for c in [0, count) on up to num_threads threads (the caller
// is one of them). Each call must write only its own output, so that the
// results do not depend on the schedule.
template <typename Work>
void ForEachChunk(int count, int num_threads, Work&& work) {
  const int threads = std::max(1, std::min(num_threads, count));
  if (threads == 1) {
    for (int c = 0; c < count; ++c) work(c);
    return;
  }
  std::atomic<int> next{0};
  auto run = [&]() {
    for (int c = next++; c < count; c = next++) work(c);
  };
  std::vector<std::thread> pool;
  pool.reserve(threads - 1);
  for (int t = 1; t < threads; ++t) pool.emplace_back(run);
  run();
  for (std::thread& t : pool) t.join();
}

}  // namespace armcal::internal
