// METIS's two entry points that SuiteSparse's CHOLMOD calls, answered with
// the trivial valid results: the identity ordering for METIS_NodeND and the
// whole graph as the separator for METIS_ComputeVertexSeparator.
//
// Why: the programs are linked statically (cmake/StaticPrograms.cmake) and
// Debian ships METIS only as a shared library. CHOLMOD, and through it Ceres,
// refer to METIS, but the programs never reach it: they use Ceres's dense
// solvers only (DENSE_QR for inverse kinematics, DENSE_SVD for
// ceres::Covariance). Should a sparse solver ever run in a program, the
// factorisation would still be right, only without METIS's fill reduction —
// CHOLMOD itself falls back to the identity ordering for graphs METIS cannot
// handle, and treats an all-separator bisection as "no separator". The
// library libarmcal links the real METIS.
//
// idx_t is 32 bits, as in Debian's METIS (CHOLMOD's 32-bit interface passes
// its int arrays to METIS without copying them).
#include <cstdint>

namespace {
using idx_t = int32_t;
constexpr int kMetisOk = 1;  // METIS_OK
}  // namespace

extern "C" {

int METIS_NodeND(idx_t* num_vertices, idx_t* /*xadj*/, idx_t* /*adjncy*/, idx_t* /*vwgt*/,
                 idx_t* /*options*/, idx_t* perm, idx_t* iperm) {
  for (idx_t i = 0; i < *num_vertices; ++i) perm[i] = iperm[i] = i;
  return kMetisOk;
}

int METIS_ComputeVertexSeparator(idx_t* num_vertices, idx_t* /*xadj*/, idx_t* /*adjncy*/,
                                 idx_t* vwgt, idx_t* /*options*/, idx_t* separator_weight,
                                 idx_t* part) {
  idx_t weight = 0;
  for (idx_t i = 0; i < *num_vertices; ++i) {
    part[i] = 2;  // in the separator
    weight += vwgt != nullptr ? vwgt[i] : 1;
  }
  *separator_weight = weight;
  return kMetisOk;
}

}  // extern "C"
