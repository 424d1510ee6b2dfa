#include "process_heap.h"

#include <malloc.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstdlib>

namespace armcal::app {
namespace {

constexpr uintptr_t kHugePage = uintptr_t{2} << 20;
// glibc's chunk layout: a block is preceded by a two-word header, and a chunk
// of a request n spans n + one word, rounded up to 16 bytes.
constexpr size_t kWord = sizeof(size_t);

char* AlignUp(char* p) {
  return reinterpret_cast<char*>((reinterpret_cast<uintptr_t>(p) + kHugePage - 1) &
                                 ~(kHugePage - 1));
}
char* AlignDown(char* p) {
  return reinterpret_cast<char*>(reinterpret_cast<uintptr_t>(p) & ~(kHugePage - 1));
}

}  // namespace

ProcessHeap ConfigureProcessHeap(size_t reserve_bytes) {
  ProcessHeap heap;
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  // The sanitizer's allocator is not glibc's; a reserved block would only
  // cost shadow memory.
  return heap;
#endif
  reserve_bytes = std::min(reserve_bytes, size_t{1} << 30);  // mallopt takes an int
  mallopt(M_MMAP_THRESHOLD, 32 << 20);                       // glibc's largest
  // Free memory at the heap's top is returned only beyond the reservation
  // plus 256 MiB, so neither the reservation nor a big run's buffers are.
  mallopt(M_TRIM_THRESHOLD, static_cast<int>(reserve_bytes + (size_t{256} << 20)));
  // With mmap off for a moment, a block of `reserve_bytes` can only come from
  // the heap, which glibc extends for it in one brk. Nothing inside the block
  // is touched; its end gets the top's header, outside the huge part.
  constexpr int kDefaultMmapMax = 65536;  // glibc's M_MMAP_MAX default
  char* const old_break = static_cast<char*>(sbrk(0));
  mallopt(M_MMAP_MAX, 0);
  char* volatile grow = static_cast<char*>(std::malloc(reserve_bytes));
  mallopt(M_MMAP_MAX, kDefaultMmapMax);
  char* const new_break = static_cast<char*>(sbrk(0));
  if (grow == nullptr) return heap;
  // Addresses as integers: the block is freed below, and the compiler may
  // not reason about a freed block's address.
  char* const chunk = reinterpret_cast<char*>(reinterpret_cast<uintptr_t>(grow) - 2 * kWord);
  std::free(grow);  // merges back into the top, which starts at `chunk` again
  // Only if the block came from the old top, in place (the heap can be
  // discontiguous, e.g. after a failed brk under RLIMIT_DATA).
  if (old_break == reinterpret_cast<char*>(-1) || chunk >= old_break ||
      new_break < chunk + reserve_bytes) {
    return heap;
  }
  // At least 1 MiB below the huge part, so that the filler is a block no free
  // list holds.
  char* const begin = AlignUp(chunk + (size_t{1} << 20));
  char* const end = AlignDown(chunk + reserve_bytes);
  if (end <= begin) return heap;
  // Marked before anything in it is touched: a 4 KiB page already mapped in a
  // 2 MiB range keeps that range in small pages.
  if (madvise(begin, static_cast<size_t>(end - begin), MADV_HUGEPAGE) != 0) return heap;
  heap.huge_begin = begin;
  heap.huge_end = end;
  // The filler's chunk ends exactly at `begin`, where the top then starts.
  char* volatile filler =
      static_cast<char*>(std::malloc(static_cast<size_t>(begin - chunk) - kWord));
  heap.top_moved =
      reinterpret_cast<uintptr_t>(filler) == reinterpret_cast<uintptr_t>(chunk) + 2 * kWord;
  if (!heap.top_moved) std::free(filler);  // misplaced: leave the heap's order alone
  return heap;                             // the filler is never freed: its pages are never touched
}

bool PopulateStack(size_t bytes) {
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  return false;  // the sanitizers' fake stacks and shadow: nothing to gain
#endif
#ifndef MADV_POPULATE_WRITE
  constexpr int MADV_POPULATE_WRITE = 23;  // Linux 5.14; older headers lack it
#endif
  const long page = sysconf(_SC_PAGESIZE);
  if (page <= 0) return false;
  char here = 0;
  const uintptr_t frame = reinterpret_cast<uintptr_t>(&here) & ~static_cast<uintptr_t>(page - 1);
  // A range reaching below the stack's mapping fails as a whole (ENOMEM):
  // then half as much, down to one page.
  const size_t page_mask = ~static_cast<size_t>(page - 1);
  for (size_t size = bytes & page_mask; size >= static_cast<size_t>(page);
       size = (size / 2) & page_mask) {
    if (size > frame) continue;
    if (madvise(reinterpret_cast<void*>(frame - size), size, MADV_POPULATE_WRITE) == 0) return true;
    if (errno != ENOMEM) return false;  // EINVAL: a kernel without it
  }
  return false;
}

}  // namespace armcal::app
