// ConfigureProcessHeap: the heap's top moves to a 2 MiB boundary of a region
// marked for huge pages, the allocator keeps working, and when the heap
// cannot grow (RLIMIT_DATA) nothing is changed. One test: the function is
// meant to be called once per process.
#include "process_heap.h"

#include <gtest/gtest.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace armcal::app {
namespace {

constexpr uintptr_t kHugePage = uintptr_t{2} << 20;

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// The smaps entry of the mapping that contains `address`.
std::string SmapsEntry(const void* address) {
  std::ifstream in("/proc/self/smaps");
  const uintptr_t a = reinterpret_cast<uintptr_t>(address);
  std::string line, entry;
  bool inside = false;
  while (std::getline(in, line)) {
    uintptr_t begin = 0, end = 0;
    char dash = 0;
    std::istringstream head(line);
    if (head >> std::hex >> begin >> dash >> end && dash == '-' && line.find(':') > 12) {
      if (inside) break;
      inside = begin <= a && a < end;
    }
    if (inside) entry += line + "\n";
  }
  return entry;
}

// Allocates, fills and frees blocks of many sizes; returns a checksum that
// depends on every byte written.
uint64_t ExerciseAllocator() {
  std::vector<char*> blocks;
  uint64_t sum = 0;
  for (int i = 1; i <= 400; ++i) {
    const size_t size = static_cast<size_t>((i * 7919) % 300000 + 1);
    char* block = static_cast<char*>(std::malloc(size));
    if (block == nullptr) return 0;
    std::memset(block, i & 0xff, size);
    blocks.push_back(block);
    if (i % 3 == 0) {
      sum += static_cast<unsigned char>(blocks.front()[0]);
      std::free(blocks.front());
      blocks.erase(blocks.begin());
    }
  }
  for (char* b : blocks) {
    sum += static_cast<unsigned char>(b[0]);
    std::free(b);
  }
  return sum;
}

TEST(ProcessHeap, MovesTheTopIntoHugePagesAndFallsBackWhenTheHeapCannotGrow) {
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  GTEST_SKIP() << "the sanitizer's allocator is not glibc's: "
                  "ConfigureProcessHeap does nothing";
#endif
  const uint64_t expected_sum = ExerciseAllocator();
  ASSERT_GT(expected_sum, 0u);

  // A child whose data limit leaves no room for the reservation: the heap is
  // left as it was and allocation still works.
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    rlimit limit{};
    getrlimit(RLIMIT_DATA, &limit);
    // Room for the test's own allocations (mmapped), none for 256 MiB more.
    limit.rlim_cur = 192u << 20;
    setrlimit(RLIMIT_DATA, &limit);
    const ProcessHeap heap = ConfigureProcessHeap();
    const bool unchanged = heap.huge_begin == nullptr && !heap.top_moved;
    _exit(unchanged && ExerciseAllocator() == expected_sum ? 0 : 3);
  }
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << "with RLIMIT_DATA the heap must stay as it was";

  const size_t reserve = size_t{256} << 20;  // the default, as the programs use it
  const ProcessHeap heap = ConfigureProcessHeap();
  ASSERT_NE(heap.huge_begin, nullptr);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(heap.huge_begin) % kHugePage, 0u);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(heap.huge_end) % kHugePage, 0u);
  EXPECT_GE(static_cast<size_t>(heap.huge_end - heap.huge_begin), reserve - 2 * kHugePage);
  EXPECT_TRUE(heap.top_moved);

  // The next block comes from the moved top, at the start of the huge part.
  char* const block = static_cast<char*>(std::malloc(size_t{4} << 20));
  ASSERT_NE(block, nullptr);
  EXPECT_GE(block, heap.huge_begin);
  EXPECT_LT(block, heap.huge_begin + 4096);
  std::memset(block, 1, size_t{4} << 20);

  const std::string smaps = SmapsEntry(block);
  ASSERT_FALSE(smaps.empty());
  const std::string mode = ReadFile("/sys/kernel/mm/transparent_hugepage/enabled");
  if (!mode.empty() && mode.find("[never]") == std::string::npos) {
    const size_t field = smaps.find("THPeligible:");
    ASSERT_NE(field, std::string::npos) << smaps;
    EXPECT_EQ(std::stoi(smaps.substr(field + 12)), 1) << smaps;
  }
  std::free(block);
  EXPECT_EQ(ExerciseAllocator(), expected_sum);
}

// Pages of [begin, begin + bytes) resident now (mincore).
size_t ResidentPages(uintptr_t begin, size_t bytes) {
  const size_t page = static_cast<size_t>(sysconf(_SC_PAGESIZE));
  std::vector<unsigned char> resident(bytes / page);
  if (mincore(reinterpret_cast<void*>(begin), bytes, resident.data()) != 0) return 0;
  size_t count = 0;
  for (unsigned char r : resident) count += r & 1;
  return count;
}

TEST(ProcessHeap, PopulateStackMakesTheStackBelowTheCallerResident) {
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  GTEST_SKIP() << "PopulateStack does nothing under a sanitizer";
#endif
  const size_t page = static_cast<size_t>(sysconf(_SC_PAGESIZE));
  const size_t bytes = 64 << 10;
  // On a new thread's stack (fresh memory): not resident before, all after.
  size_t before = 0, after = 0;
  bool populated = false;
  int error = 0;
  std::thread([&] {
    char here = 0;
    const uintptr_t frame = reinterpret_cast<uintptr_t>(&here) & ~(page - 1);
    before = ResidentPages(frame - bytes, bytes);
    populated = PopulateStack(bytes);
    error = errno;
    after = ResidentPages(frame - bytes, bytes);
  }).join();
  if (!populated && error == EINVAL) GTEST_SKIP() << "no MADV_POPULATE_WRITE in this kernel";
  ASSERT_TRUE(populated);
  EXPECT_LT(before, bytes / page / 2);
  EXPECT_EQ(after, bytes / page);
  // More than the main thread's stack mapping holds: a part is populated.
  EXPECT_TRUE(PopulateStack(size_t{1} << 30));
}

}  // namespace
}  // namespace armcal::app
