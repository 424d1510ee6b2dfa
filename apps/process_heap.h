// The programs' heap: freed memory kept, and most of it in 2 MiB pages; and
// their stack made resident at once (PopulateStack).
//
// On the virtual machines armcal is measured on, the first touch of a fresh
// 4 KiB page costs about 10 µs (the host backs guest memory lazily) and a run
// touches every page it allocates: a 50-pose calibration took 330 page
// faults, a 100,000-pose one 12,600 (130 ms of its 0.56 s). One fault on a
// transparent huge page costs about 0.2 ms and provides 512 pages' worth.
//
// ConfigureProcessHeap therefore
//  1. keeps freed memory with the process (mmap threshold 32 MiB; the heap is
//     trimmed only beyond the reservation plus 256 MiB),
//     since the evaluations free and reallocate buffers of the same sizes;
//  2. extends glibc's main heap once by `reserve_bytes` of address space and
//     marks its 2 MiB-aligned part MADV_HUGEPAGE;
//  3. moves the heap's top to the start of that part (a filler block below it
//     is never freed), so that what the program allocates next, from the main
//     thread, lands in huge pages.
// Only address space is reserved: a page becomes resident when it is touched,
// so peak memory grows by at most the unused part of the last huge page
// touched. When the kernel has THP set to "never", or the heap cannot grow,
// the heap simply stays in 4 KiB pages; under AddressSanitizer nothing is done.
//
//   int main(int argc, char** argv) {
//     armcal::app::ConfigureProcessHeap();   // first, from the main thread
//     ...
//   }
//
// For programs only: a library must not rearrange its host process's heap.
// Not thread safe: call it before any thread starts.
#pragma once

#include <cstddef>

namespace armcal::app {

struct ProcessHeap {
  char* huge_begin = nullptr;  // [huge_begin, huge_end): marked MADV_HUGEPAGE,
  char* huge_end = nullptr;    // both 2 MiB aligned; empty when not done
  bool top_moved = false;      // the next allocations start at huge_begin
};

/// See the file comment. The default reservation covers the working memory of
/// about 400,000 reference poses; beyond it the heap grows in 4 KiB pages.
/// At most 1 GiB is reserved.
ProcessHeap ConfigureProcessHeap(size_t reserve_bytes = size_t{256} << 20);

/// Makes the `bytes` of stack below the caller's frame resident in one call
/// (MADV_POPULATE_WRITE, Linux 5.14) instead of a page fault per 4 KiB page
/// as the stack deepens: Eigen's products block on the stack, and a 50-pose
/// run took 18 faults there. When the range reaches below the stack's
/// mapping (the kernel maps 128 KiB or more at exec), half as much is tried,
/// down to a page; false when nothing was populated (a kernel without
/// MADV_POPULATE_WRITE, or under a sanitizer).
bool PopulateStack(size_t bytes = size_t{96} << 10);

}  // namespace armcal::app
