// apps/static_runtime/: the libunwind subset glog's stack traces use, over
// the compiler's unwinder; METIS's two entry points with their trivial valid
// results; the wrapped getpwuid_r and dlopen. Linked here into an ordinary
// test program; glog's own calls resolve to these definitions too (the
// program's symbols come first).
#define UNW_LOCAL_ONLY
#include <glog/logging.h>
#include <gtest/gtest.h>
#include <libunwind.h>
#include <pwd.h>

#include <cerrno>
#include <cstdint>
#include <vector>

extern "C" int __wrap_getpwuid_r(uid_t, passwd*, char*, size_t, passwd**);
extern "C" void* __wrap_dlopen(const char*, int);
extern "C" int METIS_NodeND(int32_t*, int32_t*, int32_t*, int32_t*, int32_t*, int32_t*, int32_t*);
extern "C" int METIS_ComputeVertexSeparator(int32_t*, int32_t*, int32_t*, int32_t*, int32_t*,
                                            int32_t*, int32_t*);

namespace {

struct Walk {
  std::vector<uintptr_t> ips;
  uintptr_t inner_return = 0;  // where Inner returns to, in Outer
  uintptr_t outer_return = 0;  // where Outer returns to, in the test
};

__attribute__((noinline)) void Inner(Walk* walk) {
  walk->inner_return = reinterpret_cast<uintptr_t>(__builtin_return_address(0));
  unw_context_t context;
  unw_cursor_t cursor;
  ASSERT_EQ(unw_getcontext(&context), 0);
  ASSERT_EQ(unw_init_local(&cursor, &context), 0);
  for (int i = 0; i < 200; ++i) {
    unw_word_t ip = 0;
    ASSERT_EQ(unw_get_reg(&cursor, UNW_REG_IP, &ip), 0);
    walk->ips.push_back(ip);
    if (unw_step(&cursor) <= 0) break;
  }
  asm volatile("" ::: "memory");  // no tail position for the calls above
}

__attribute__((noinline)) void Outer(Walk* walk) {
  walk->outer_return = reinterpret_cast<uintptr_t>(__builtin_return_address(0));
  Inner(walk);
  asm volatile("" ::: "memory");
}

TEST(UnwindBacktrace, WalksFromTheCallerOutwards) {
  Walk walk;
  Outer(&walk);
  ASSERT_GE(walk.ips.size(), 4u);  // Inner, Outer, this test, gtest...
  // The first frame is Inner itself (its instruction pointer inside it),
  // then the return addresses of each caller.
  const uintptr_t inner = reinterpret_cast<uintptr_t>(&Inner);
  EXPECT_GT(walk.ips[0], inner);
  EXPECT_LT(walk.ips[0], inner + 4096);
  EXPECT_EQ(walk.ips[1], walk.inner_return);
  EXPECT_EQ(walk.ips[2], walk.outer_return);
  EXPECT_LT(walk.ips.size(), 200u);  // the walk ends
}

TEST(UnwindBacktrace, OnlyTheInstructionPointerIsKnown) {
  unw_context_t context;
  unw_cursor_t cursor;
  ASSERT_EQ(unw_getcontext(&context), 0);
  ASSERT_EQ(unw_init_local(&cursor, &context), 0);
  unw_word_t value = 0;
  EXPECT_LT(unw_get_reg(&cursor, UNW_REG_SP, &value), 0);
  int steps = 0;
  while (unw_step(&cursor) > 0) ++steps;
  EXPECT_GT(steps, 0);
  EXPECT_EQ(unw_step(&cursor), 0);  // stays at the end
  EXPECT_EQ(unw_get_reg(&cursor, UNW_REG_IP, &value), 0);
}

void FailCheck() { CHECK(false) << "deliberate"; }

// A failed CHECK records its stack trace through these functions after
// printing the message and before printing the trace's heading, so a walk
// that crashed or hung would lose the heading. (Debian's glog prints no
// frames under the heading, with libunwind as with these.)
TEST(UnwindBacktraceDeathTest, GlogCheckFailureWalksTheStack) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_DEATH(FailCheck(), "deliberate(.|\n)*Check failure stack trace");
}

TEST(MetisIdentity, OrderingIsTheIdentity) {
  int32_t n = 5;
  std::vector<int32_t> xadj = {0, 1, 3, 5, 7, 8}, adjncy = {1, 0, 2, 1, 3, 2, 4, 3};
  std::vector<int32_t> perm(n, -1), iperm(n, -1);
  EXPECT_EQ(
      METIS_NodeND(&n, xadj.data(), adjncy.data(), nullptr, nullptr, perm.data(), iperm.data()),
      1);  // METIS_OK
  for (int32_t i = 0; i < n; ++i) {
    EXPECT_EQ(perm[i], i);
    EXPECT_EQ(iperm[i], i);
  }
}

TEST(MetisIdentity, SeparatorIsTheWholeGraph) {
  int32_t n = 3, weight = 0;
  std::vector<int32_t> xadj = {0, 1, 3, 4}, adjncy = {1, 0, 2, 1}, vwgt = {2, 3, 4};
  std::vector<int32_t> part(n, -1);
  EXPECT_EQ(METIS_ComputeVertexSeparator(&n, xadj.data(), adjncy.data(), vwgt.data(), nullptr,
                                         &weight, part.data()),
            1);
  EXPECT_EQ(weight, 9);
  for (int32_t p : part) EXPECT_EQ(p, 2);  // 2: in the separator
  EXPECT_EQ(METIS_ComputeVertexSeparator(&n, xadj.data(), adjncy.data(), nullptr, nullptr, &weight,
                                         part.data()),
            1);
  EXPECT_EQ(weight, 3);
}

TEST(NoSystemLookups, NoUserAndNoLoading) {
  passwd entry{};
  char buffer[256];
  passwd* result = &entry;
  EXPECT_EQ(__wrap_getpwuid_r(0, &entry, buffer, sizeof(buffer), &result), 0);
  EXPECT_EQ(result, nullptr);  // POSIX "not found"
  errno = 0;
  EXPECT_EQ(__wrap_dlopen("libm.so.6", 0), nullptr);
  EXPECT_EQ(errno, ENOSYS);
}

}  // namespace
