// The part of libunwind's local API that glog uses for its stack traces
// (unw_getcontext, unw_init_local, unw_get_reg(UNW_REG_IP), unw_step), on top
// of the compiler's own unwinder, _Unwind_Backtrace.
//
// Why: the programs are linked as static position-independent executables
// (cmake/StaticPrograms.cmake), and Debian's libunwind.a is not
// position-independent; its shared library cannot be linked into a static
// program. glog's LOG(FATAL) and CHECK failure traces are the only callers.
//
// Semantics kept from libunwind: unw_init_local starts at its caller's frame;
// unw_get_reg(UNW_REG_IP) gives the frame's instruction pointer (a return
// address for all frames but the first); unw_step returns > 0 while there is a
// next frame and 0 at the end. The whole trace (up to 124 frames) is taken by
// unw_init_local and kept in the cursor, which libunwind declares opaque.
#define UNW_LOCAL_ONLY
#include <libunwind.h>
#include <unwind.h>

#include <cstdint>

namespace {

struct Trace {
  unw_word_t num_frames;
  unw_word_t frame;
  unw_word_t skip;  // frames of the unwinder itself
  unw_word_t ips[UNW_TDEP_CURSOR_LEN - 3];
};
static_assert(sizeof(Trace) <= sizeof(unw_cursor_t), "the trace must fit libunwind's cursor");
constexpr unw_word_t kMaxFrames = UNW_TDEP_CURSOR_LEN - 3;

_Unwind_Reason_Code CollectFrame(_Unwind_Context* context, void* argument) {
  Trace* trace = static_cast<Trace*>(argument);
  if (trace->skip > 0) {
    --trace->skip;
    return _URC_NO_REASON;
  }
  int before_instruction = 0;
  const uintptr_t ip = _Unwind_GetIPInfo(context, &before_instruction);
  if (ip == 0 || trace->num_frames == kMaxFrames) return _URC_END_OF_STACK;
  trace->ips[trace->num_frames++] = ip;
  return _URC_NO_REASON;
}

Trace* TraceOf(unw_cursor_t* cursor) { return reinterpret_cast<Trace*>(cursor); }

}  // namespace

extern "C" {

// The context is not needed: _Unwind_Backtrace captures its own.
int unw_tdep_getcontext(unw_tdep_context_t*) { return 0; }

__attribute__((noinline)) int unw_init_local(unw_cursor_t* cursor, unw_context_t*) {
  Trace* trace = TraceOf(cursor);
  trace->num_frames = 0;
  trace->frame = 0;
  trace->skip = 1;  // unw_init_local's own frame
  _Unwind_Backtrace(CollectFrame, trace);
  return trace->num_frames > 0 ? UNW_ESUCCESS : -UNW_EUNSPEC;
}

int unw_get_reg(unw_cursor_t* cursor, unw_regnum_t reg, unw_word_t* value) {
  const Trace* trace = TraceOf(cursor);
  if (reg != UNW_REG_IP || trace->frame >= trace->num_frames) return -UNW_EBADREG;
  *value = trace->ips[trace->frame];
  return UNW_ESUCCESS;
}

int unw_step(unw_cursor_t* cursor) {
  Trace* trace = TraceOf(cursor);
  if (trace->frame + 1 >= trace->num_frames) return 0;
  ++trace->frame;
  return 1;
}

}  // extern "C"
