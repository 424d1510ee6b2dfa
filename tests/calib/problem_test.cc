// The calibration problem on Ceres: whitened residuals, the autodiff
// Jacobian (counted columns) against central differences, the chunked QR
// against a dense one, the mask, the loss, and thread counts.
#include <gtest/gtest.h>

#include <Eigen/QR>
#include <Eigen/SVD>
#include <algorithm>

#include "../testing/seed_data.h"
#include "../testing/test_arms.h"
#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/frame_manifold.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {
namespace {

using testing::SourcePath;

// Points, seat touches on two seats and one length, for `arm`.
Observations MixedData(const ArmModel& arm, int num_points, int touches, sim::Rng* rng,
                       const BaseFrame* frame = nullptr) {
  Observations data;
  data.num_joints = arm.num_joints();
  auto random_q = [&]() {
    Eigen::VectorXd q(arm.num_joints());
    for (int j = 0; j < q.size(); ++j) q[j] = rng->Uniform(-kPi, kPi);
    return q;
  };
  for (int k = 0; k < num_points; ++k) {
    ReferencePoint p;
    p.joints_rad = random_q();
    Eigen::Vector3d x = ProbePosition(arm, p.joints_rad.data());
    if (frame) x = frame->ToInstrument(x);
    p.position_mm =
        x + Eigen::Vector3d(rng->Uniform(-1, 1), rng->Uniform(-1, 1), rng->Uniform(-1, 1));
    p.sigma_mm = {0.5, 1.0, 2.0};
    p.has_sigma = k % 2 == 0;
    data.points.push_back(p);
  }
  for (int k = 0; k < touches; ++k) {
    SeatTouch t;
    t.joints_rad = random_q();
    t.seat = k % 2 ? "B" : "A";
    t.sigma_mm = {0.01, 0.02, 0.03};
    t.has_sigma = true;
    data.seat_touches.push_back(t);
  }
  if (touches >= 2) data.lengths.push_back({"A", "B", 500.0, 0.001, {}});
  return data;
}

// Central differences of the residuals w.r.t. every counted parameter, each
// perturbed through a new problem built from perturbed starting values (the
// rotation by q ⊗ Exp(h·e_k), the manifold's own tangent).
Eigen::MatrixXd NumericJacobian(const ArmModel& arm, const Observations& data,
                                const CalibrationProblem::Options& options) {
  const CalibrationProblem reference(arm, data, options);
  const int p = reference.num_counted();
  Eigen::MatrixXd jacobian(reference.num_residuals(), p);
  for (int c = 0; c < p; ++c) {
    const ParameterEntry& e = reference.entries()[reference.counted()[c]];
    Eigen::VectorXd side[2];
    for (int s = 0; s < 2; ++s) {
      const double h = (s == 0 ? 1.0 : -1.0) * 1e-6;
      ArmModel m = arm;
      CalibrationProblem::Options o = options;
      o.initial_seats = reference.CurrentSeats();
      if (e.id.kind == ParameterKind::kSeat) {
        const std::string seat = e.name.substr(5, e.name.size() - 7);
        o.initial_seats[seat][e.index] += h;
      } else if (e.id.kind == ParameterKind::kFrameRotation) {
        double omega[3] = {0, 0, 0};
        omega[e.index] = h;
        const Eigen::Quaterniond& q = o.initial_frame.rotation;
        const double in[4] = {q.w(), q.x(), q.y(), q.z()};
        double out[4];
        BaseFrameRotationManifold().Plus(in, omega, out);
        o.initial_frame.rotation = Eigen::Quaterniond(out[0], out[1], out[2], out[3]);
      } else if (e.id.kind == ParameterKind::kFrameTranslation) {
        o.initial_frame.translation[e.index] += h;
      } else {
        SetParameter(&m, e.id, GetParameter(m, e.id) + h);
      }
      CalibrationProblem perturbed(m, data, o);
      perturbed.Evaluate(false, 1, nullptr, &side[s]);
    }
    jacobian.col(c) = (side[0] - side[1]) / 2e-6;
  }
  return jacobian;
}

TEST(CalibrationProblem, ResidualsAreWhitenedModelMinusMeasurement) {
  sim::Rng rng(3);
  const ArmModel arm = testing::RandomArm(7, &rng);
  const Observations data = MixedData(arm, 6, 0, &rng);
  CalibrationProblem::Options options;
  options.default_sigma_mm = 0.25;
  const CalibrationProblem problem(arm, data, options);
  Eigen::VectorXd r;
  problem.Evaluate(false, 1, nullptr, &r);
  ASSERT_EQ(r.size(), problem.num_residuals());
  const std::vector<Eigen::Vector3d> errors = problem.PoseErrors(r);
  for (size_t k = 0; k < data.points.size(); ++k) {
    const ReferencePoint& p = data.points[k];
    const Eigen::Vector3d sigma = p.has_sigma ? p.sigma_mm : Eigen::Vector3d::Constant(0.25);
    const Eigen::Vector3d expected =
        (ProbePosition(arm, p.joints_rad.data()) - p.position_mm).cwiseQuotient(sigma);
    EXPECT_LT((r.segment<3>(3 * k) - expected).norm(), 1e-9 * (1 + expected.norm())) << k;
    EXPECT_LT((errors[k] - (ProbePosition(arm, p.joints_rad.data()) - p.position_mm)).norm(), 1e-9)
        << k;
  }
}

// A library caller's pose of another joint count, or a length naming a seat
// no pose touches, is refused: the cost functions would read beyond the
// readings, and the length's seat block beyond the seats.
TEST(CalibrationProblem, RefusesDataThatWouldIndexBeyondIt) {
  sim::Rng rng(3);
  const ArmModel arm = testing::RandomArm(7, &rng);
  Observations data = MixedData(arm, 6, 0, &rng);
  data.points[2].joints_rad.conservativeResize(6);
  EXPECT_THROW(CalibrationProblem(arm, data, {}), std::invalid_argument);
  data = MixedData(arm, 6, 0, &rng);
  SeatTouch touch;
  touch.seat = "A";
  touch.joints_rad = data.points[0].joints_rad;
  data.seat_touches = {touch, touch};
  data.lengths.push_back({"A", "Z", 100.0, 0.001, {}});
  EXPECT_THROW(CalibrationProblem(arm, data, {}), std::invalid_argument);
}

// Solve and ScopedMask refuse held flags of another count, the pose
// functions residuals of another count, and Solve the options on which
// Ceres aborts (CalibrationOptions::solver) as ceres::Solve refuses invalid
// ones.
TEST(CalibrationProblem, SolveRefusesWhatCeresWouldAbortOn) {
  sim::Rng rng(4);
  const ArmModel arm = testing::RandomArm(3, &rng);
  CalibrationProblem problem(arm, MixedData(arm, 20, 0, &rng), {});
  const std::vector<bool> held(problem.num_counted(), false);
  ceres::Solver::Options solver;
  EXPECT_THROW(problem.Solve(std::vector<bool>(2, false), solver), std::invalid_argument);
  EXPECT_THROW(CalibrationProblem::ScopedMask(&problem, {true}), std::invalid_argument);
  EXPECT_THROW(problem.PoseResidualNorms(Eigen::VectorXd::Zero(3)), std::invalid_argument);
  EXPECT_THROW(problem.PoseErrors(Eigen::VectorXd::Zero(3)), std::invalid_argument);
  // Ceres's evaluation CHECKs its threads, and the problem's own CHECKs
  // aborted too: each is an exception now.
  Eigen::VectorXd residuals;
  EXPECT_THROW(problem.Evaluate(false, 0, nullptr, &residuals), std::invalid_argument);
  EXPECT_THROW(problem.Factor(false, 0), std::invalid_argument);
  EXPECT_THROW(problem.VisitJacobianRows(-1, [](const JacobianRun&) {}), std::invalid_argument);
  EXPECT_THROW(problem.Cost(0), std::invalid_argument);
  EXPECT_THROW(problem.SetLoss(LossType::kHuber, 1.0), std::logic_error);  // no robust_loss
  ParameterPriors priors;
  priors.sigma["d1"] = -1.0;
  EXPECT_THROW(problem.SetPriors(priors), std::invalid_argument);
  priors.sigma["d1"] = 0.1;
  priors.center["d1"] = std::nan("");
  EXPECT_THROW(problem.SetPriors(priors), std::invalid_argument);
  priors.center.clear();
  problem.SetPriors(priors);
  EXPECT_THROW(problem.SetPriors(priors), std::logic_error);  // at most once
  CalibrationProblem::Options robust;
  robust.robust_loss = true;
  CalibrationProblem lossy(arm, MixedData(arm, 20, 0, &rng), robust);
  EXPECT_THROW(lossy.SetLoss(LossType::kCauchy, std::nan("")), std::invalid_argument);
  EXPECT_THROW(lossy.SetLoss(LossType::kHuber, -1.0), std::invalid_argument);
  lossy.SetLoss(LossType::kHuber, 0.0);  // the automatic scale of data that fit exactly
  lossy.SetLoss(LossType::kNone, 0.0);   // no scale needed
  EXPECT_THROW(lossy.SetLossInSigmas(LossType::kHuber, -1.0), std::invalid_argument);
  EXPECT_THROW(problem.SetLossInSigmas(LossType::kHuber, 1.0), std::logic_error);
  // In units of each pose's own σ (these differ: 1 mm, and 0.5, 1, 2 mm per
  // axis): Huber's ρ′ leaves 1 at s = a² for every pose. In mm it leaves 1
  // where a / σ does.
  lossy.SetLossInSigmas(LossType::kHuber, 2.0);
  for (int k = 0; k < lossy.num_poses(); ++k) {
    EXPECT_EQ(lossy.PoseLoss(k, 3.99)[1], 1.0) << k;
    EXPECT_LT(lossy.PoseLoss(k, 4.01)[1], 1.0) << k;
  }
  solver.linear_solver_type = ceres::CGNR;
  solver.preconditioner_type = ceres::CLUSTER_JACOBI;
  const ceres::Solver::Summary refused = problem.Solve(held, solver);
  EXPECT_EQ(refused.termination_type, ceres::FAILURE);
  EXPECT_EQ(refused.message,
            "CGNR takes the IDENTITY or JACOBI preconditioner, got CLUSTER_JACOBI");
  solver.preconditioner_type = ceres::JACOBI;
  EXPECT_TRUE(problem.Solve(held, solver).IsSolutionUsable());
}

TEST(CalibrationProblem, AutoDiffJacobianMatchesCentralDifferences) {
  sim::Rng rng(5);
  for (const bool framed : {false, true}) {
    const ArmModel arm = testing::RandomArm(7, &rng);
    BaseFrame frame;
    frame.rotation =
        Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()));
    frame.translation = {100, -200, 50};
    const Observations data = MixedData(arm, 5, 6, &rng, framed ? &frame : nullptr);
    CalibrationProblem::Options options;
    options.count_probe_xy = true;
    options.estimate_base_frame = framed;
    options.initial_frame = frame;
    const CalibrationProblem problem(arm, data, options);
    EXPECT_EQ(problem.num_counted(), 4 * 7 + 3 + 6 + (framed ? 6 : 0));
    Eigen::MatrixXd analytic;
    problem.Evaluate(false, 1, &analytic, nullptr);
    const Eigen::MatrixXd numeric = NumericJacobian(arm, data, options);
    for (int c = 0; c < analytic.cols(); ++c) {
      const double scale = 1.0 + numeric.col(c).cwiseAbs().maxCoeff();
      EXPECT_LT((analytic.col(c) - numeric.col(c)).cwiseAbs().maxCoeff(), 2e-5 * scale)
          << (framed ? "framed " : "") << problem.entries()[problem.counted()[c]].name;
    }
  }
}

// A loss is Ceres's: the corrected residuals and Jacobian of a pose are
// those of ceres::CauchyLoss applied by hand to the plain ones.
TEST(CalibrationProblem, LossIsAppliedPerPoseAsCeresDoes) {
  sim::Rng rng(7);
  const ArmModel arm = testing::RandomArm(6, &rng);
  const Observations data = MixedData(arm, 8, 6, &rng);
  CalibrationProblem::Options options;
  options.robust_loss = true;
  CalibrationProblem problem(arm, data, options);
  Eigen::MatrixXd plain_j, robust_j;
  Eigen::VectorXd plain_r, robust_r;
  problem.Evaluate(false, 1, &plain_j, &plain_r);
  problem.Evaluate(true, 1, &robust_j, &robust_r);
  EXPECT_EQ(robust_r, plain_r);  // no loss set yet: the same values
  const double a_mm = 0.5;
  problem.SetLoss(LossType::kCauchy, a_mm);
  EXPECT_EQ(problem.loss_type(), LossType::kCauchy);
  problem.Evaluate(true, 1, &robust_j, &robust_r);
  const int num_points = static_cast<int>(data.points.size());
  double cost = 0.0;
  for (int k = 0; k < problem.num_poses(); ++k) {
    const Eigen::Vector3d sigma =
        k < num_points
            ? (data.points[k].has_sigma ? data.points[k].sigma_mm : Eigen::Vector3d::Ones())
            : data.seat_touches[k - num_points].sigma_mm;
    double rho[3];
    ceres::CauchyLoss(a_mm * sigma.cwiseInverse().mean())
        .Evaluate(plain_r.segment<3>(3 * k).squaredNorm(), rho);
    cost += 0.5 * rho[0];
    EXPECT_NE(robust_r.segment<3>(3 * k), plain_r.segment<3>(3 * k)) << k;
  }
  for (int k = 0; k < static_cast<int>(data.lengths.size()); ++k) {
    const double r = plain_r[3 * problem.num_poses() + k];
    cost += 0.5 * r * r;  // lengths are not robustified
    EXPECT_EQ(robust_r[3 * problem.num_poses() + k], r);
  }
  EXPECT_NEAR(problem.Cost(1), cost, 1e-12 * cost);
  problem.SetLoss(LossType::kNone, 0.0);
  problem.Evaluate(true, 1, &robust_j, &robust_r);
  EXPECT_EQ(robust_r, plain_r);
  EXPECT_EQ(robust_j, plain_j);
}

TEST(CalibrationProblem, StreamedQrMatchesTheDenseJacobian) {
  sim::Rng rng(11);
  const ArmModel arm = testing::RandomArm(6, &rng);
  // Two chunks of residual blocks (poses, then the length).
  const Observations data = MixedData(arm, CalibrationProblem::kResidualBlocksPerChunk, 700, &rng);
  const CalibrationProblem problem(arm, data, {});
  Eigen::MatrixXd jacobian;
  problem.Evaluate(false, 2, &jacobian, nullptr);
  const JacobianFactor factor = problem.Factor(false, 2);
  EXPECT_EQ(factor.num_rows, jacobian.rows());
  const Eigen::MatrixXd jtj = jacobian.transpose() * jacobian;
  EXPECT_LT((factor.r.transpose() * factor.r - jtj).cwiseAbs().maxCoeff(),
            1e-11 * jtj.cwiseAbs().maxCoeff());
  const Eigen::VectorXd s_dense = Eigen::JacobiSVD<Eigen::MatrixXd>(jacobian).singularValues();
  const Eigen::VectorXd s_streamed = Eigen::JacobiSVD<Eigen::MatrixXd>(factor.r).singularValues();
  for (int i = 0; i < s_dense.size(); ++i) {
    EXPECT_NEAR(s_streamed[i], s_dense[i], 1e-10 * s_dense[0]) << i;
  }
}

// VisitJacobianRows gives the dense Jacobian's rows, block after block in
// runs of blocks of one kind on the same columns (the points together; the
// touches alternate between seats A and B, so one each; the length), and
// Factor's visitor the same.
TEST(CalibrationProblem, JacobianRowsComeInRunsOfTheSameColumns) {
  sim::Rng rng(13);
  const ArmModel arm = testing::RandomArm(6, &rng);
  const Observations data = MixedData(arm, 20, 6, &rng);
  const CalibrationProblem problem(arm, data, {});
  Eigen::MatrixXd dense;
  problem.Evaluate(false, 2, &dense, nullptr);
  for (int way = 0; way < 2; ++way) {
    SCOPED_TRACE(way == 0 ? "VisitJacobianRows" : "Factor");
    Eigen::MatrixXd assembled = Eigen::MatrixXd::Zero(dense.rows(), dense.cols());
    std::vector<size_t> counts;
    size_t next_block = 0;
    int next_row = 0;
    auto visit = [&](const JacobianRun& run) {
      EXPECT_EQ(run.first, next_block);
      EXPECT_TRUE(std::is_sorted(run.columns.begin(), run.columns.end()));
      ASSERT_EQ(run.rows.cols(), static_cast<Eigen::Index>(run.columns.size()));
      for (Eigen::Index i = 0; i < run.rows.rows(); ++i) {
        for (size_t c = 0; c < run.columns.size(); ++c) {
          assembled(next_row + i, run.columns[c]) = run.rows(i, c);
        }
      }
      counts.push_back(run.count);
      next_block += run.count;
      next_row += static_cast<int>(run.rows.rows());
    };
    if (way == 0) {
      EXPECT_TRUE(problem.VisitJacobianRows(2, visit));
    } else {
      problem.Factor(false, 2, {}, visit);
    }
    EXPECT_EQ(counts, (std::vector<size_t>{20, 1, 1, 1, 1, 1, 1, 1}));
    EXPECT_EQ(next_row, dense.rows());
    EXPECT_TRUE(assembled == dense);
  }
}

// Factor's `enough` sees the R of the rows so far after each chunk but the
// last, and stops where it says so.
TEST(CalibrationProblem, FactorStopsWhereEnoughSaysSo) {
  sim::Rng rng(12);
  const ArmModel arm = testing::RandomArm(6, &rng);
  const int chunk = CalibrationProblem::kResidualBlocksPerChunk;
  const Observations data = MixedData(arm, 2 * chunk + 100, 0, &rng);
  const CalibrationProblem problem(arm, data, {});
  std::vector<int> seen;
  const JacobianFactor all = problem.Factor(false, 2, [&](const JacobianFactor& partial) {
    seen.push_back(partial.num_rows);
    return false;
  });
  // First every third pose (a chunk's worth), then the chunks in order.
  const int spread = (2 * chunk + 100 + 2) / 3;
  EXPECT_EQ(seen, (std::vector<int>{3 * spread, 3 * chunk, 6 * chunk}));
  EXPECT_EQ(all.num_rows, problem.num_residuals());
  EXPECT_TRUE(all.r == problem.Factor(false, 2).r);
  auto expect_factor_of = [&](const JacobianFactor& factor, const Observations& rows) {
    Eigen::MatrixXd jacobian;
    CalibrationProblem(arm, rows, {}).Evaluate(false, 2, &jacobian, nullptr);
    const Eigen::MatrixXd jtj = jacobian.transpose() * jacobian;
    EXPECT_LT((factor.r.transpose() * factor.r - jtj).cwiseAbs().maxCoeff(),
              1e-11 * jtj.cwiseAbs().maxCoeff());
  };
  const JacobianFactor first = problem.Factor(false, 2, [](const JacobianFactor&) { return true; });
  EXPECT_EQ(first.num_rows, 3 * spread);
  Observations every_third = data;
  every_third.points.clear();
  for (size_t k = 0; k < data.points.size(); k += 3) every_third.points.push_back(data.points[k]);
  expect_factor_of(first, every_third);
  // Not enough from the sample: the first chunk, as without it.
  int calls = 0;
  const JacobianFactor second =
      problem.Factor(false, 2, [&](const JacobianFactor&) { return ++calls == 2; });
  EXPECT_EQ(second.num_rows, 3 * chunk);
  Observations head = data;
  head.points.resize(chunk);
  expect_factor_of(second, head);
}

// Touches recorded seat by seat, with the length last: the sample holds
// touches of every seat and the length, where no prefix of a chunk does.
TEST(CalibrationProblem, FactorsSampleSpansEverySeatAndLength) {
  sim::Rng rng(14);
  const ArmModel arm = testing::RandomArm(6, &rng);
  const int chunk = CalibrationProblem::kResidualBlocksPerChunk;
  Observations data = MixedData(arm, 0, 2 * chunk, &rng);
  std::stable_sort(data.seat_touches.begin(), data.seat_touches.end(),
                   [](const SeatTouch& a, const SeatTouch& b) { return a.seat < b.seat; });
  const CalibrationProblem problem(arm, data, {});
  std::vector<int> seen;
  const JacobianFactor sample = problem.Factor(false, 2, [&](const JacobianFactor& partial) {
    seen.push_back(partial.num_rows);
    return true;
  });
  // Every third touch (the length takes one of the chunk's places, so
  // every other would be one too many), and the length's row.
  Observations spread = data;
  spread.seat_touches.clear();
  for (size_t k = 0; k < data.seat_touches.size(); k += 3) {
    spread.seat_touches.push_back(data.seat_touches[k]);
  }
  ASSERT_EQ(seen, (std::vector<int>{3 * static_cast<int>(spread.seat_touches.size()) + 1}));
  EXPECT_EQ(spread.seat_touches.front().seat, "A");
  EXPECT_EQ(spread.seat_touches.back().seat, "B");
  CalibrationProblem::Options same_seats;  // else each starts at its touches' mean FK
  same_seats.initial_seats = problem.CurrentSeats();
  Eigen::MatrixXd jacobian;
  CalibrationProblem(arm, spread, same_seats).Evaluate(false, 2, &jacobian, nullptr);
  const Eigen::MatrixXd jtj = jacobian.transpose() * jacobian;
  EXPECT_LT((sample.r.transpose() * sample.r - jtj).cwiseAbs().maxCoeff(),
            1e-11 * jtj.cwiseAbs().maxCoeff());
}

// Evaluations and factors are the same bit for bit for any thread count
// (Ceres writes each block's rows on its own); a solve's cost is a sum of
// per-thread partial sums, so solutions agree to rounding.
TEST(CalibrationProblem, ThreadCountsAgree) {
  sim::Rng rng(13);
  const ArmModel truth = testing::RandomArm(6, &rng);
  const Observations data = MixedData(truth, 3000, 0, &rng);
  ArmModel start = truth;
  for (DhLink& link : start.links) {
    link.d += 0.5;
    link.alpha += 0.002;
  }
  std::vector<double> solved[3];
  Eigen::MatrixXd factors[3];
  for (int threads : {1, 2, 3}) {
    CalibrationProblem::Options options;
    options.robust_loss = true;
    CalibrationProblem problem(start, data, options);
    factors[threads - 1] = problem.Factor(false, threads).r;
    problem.SetLoss(LossType::kHuber, 1.0);
    std::vector<bool> held(problem.num_counted(), false);
    held[problem.num_counted() - 1] = true;  // l
    held[4 * 5] = held[4 * 5 + 3] = true;    // theta6, alpha6
    ceres::Solver::Options solver;
    solver.num_threads = threads;
    solver.function_tolerance = solver.gradient_tolerance = 1e-15;
    solver.parameter_tolerance = 1e-13;
    solver.max_num_iterations = 200;
    const ceres::Solver::Summary summary = problem.Solve(held, solver);
    EXPECT_EQ(summary.termination_type, ceres::CONVERGENCE) << summary.message;
    solved[threads - 1] = problem.Values();
  }
  EXPECT_EQ(factors[0], factors[1]);  // bit for bit
  EXPECT_EQ(factors[0], factors[2]);
  for (int t = 1; t < 3; ++t) {
    for (size_t k = 0; k < solved[0].size(); ++k) {
      EXPECT_NEAR(solved[t][k], solved[0][k], 1e-9 * (1 + std::abs(solved[0][k]))) << k;
    }
  }
}

// The mask: held coordinates keep their values to the last bit, on partly
// held blocks (SubsetManifold), wholly held ones (constant blocks) and the
// frame's rotation; the resting mask is back after the solve.
TEST(CalibrationProblem, HeldParametersDoNotMove) {
  sim::Rng rng(17);
  const ArmModel truth = testing::RandomArm(6, &rng);
  BaseFrame frame;
  frame.rotation =
      Eigen::Quaterniond(Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, -1, 2).normalized()));
  frame.translation = {30, 40, -50};
  const Observations data = MixedData(truth, 200, 0, &rng, &frame);
  ArmModel start = truth;
  for (DhLink& link : start.links) link.a += 5.0;
  CalibrationProblem::Options options;
  options.estimate_base_frame = true;
  options.initial_frame = frame;
  CalibrationProblem problem(start, data, options);
  std::vector<bool> held(problem.num_counted(), false);
  std::vector<std::string> names;
  for (const std::string name : {"theta2", "d2", "a2", "alpha2", "d4", "base_rz", "base_tx"}) {
    held[std::find(problem.counted().begin(), problem.counted().end(), problem.Find(name)) -
         problem.counted().begin()] = true;
    names.push_back(name);
  }
  const ArmModel before = problem.CurrentModel();
  const BaseFrame frame_before = problem.CurrentFrame();
  ceres::Solver::Options solver;
  solver.max_num_iterations = 50;
  const ceres::Solver::Summary summary = problem.Solve(held, solver);
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.message;
  EXPECT_LT(summary.final_cost, 0.5 * summary.initial_cost);
  const ArmModel after = problem.CurrentModel();
  EXPECT_EQ(after.links[1].theta, before.links[1].theta);  // the whole block: constant
  EXPECT_EQ(after.links[1].a, before.links[1].a);
  EXPECT_EQ(after.links[3].d, before.links[3].d);  // one coordinate: SubsetManifold
  EXPECT_NE(after.links[3].a, before.links[3].a);
  EXPECT_EQ(problem.CurrentFrame().translation.x(), frame_before.translation.x());
  EXPECT_NE(problem.CurrentFrame().translation.y(), frame_before.translation.y());
  // Rotation about base z held: every step turns about x and y only, so the
  // whole change has a z part of second order at most (steps do not commute).
  const Eigen::AngleAxisd change(frame_before.rotation.inverse() * problem.CurrentFrame().rotation);
  EXPECT_GT(change.angle(), 1e-6);
  EXPECT_LE(std::abs((change.angle() * change.axis()).z()), change.angle() * change.angle());
  // At rest nothing is held: the Jacobian has every counted column.
  Eigen::MatrixXd jacobian;
  problem.Evaluate(false, 1, &jacobian, nullptr);
  EXPECT_EQ(jacobian.cols(), problem.num_counted());
  EXPECT_GT(jacobian.col(held.size() - 1).norm(), 0.0);
}

// SetValues takes the problem back to what Values() returned (the frame's
// rotation too), and refuses another count.
TEST(CalibrationProblem, SetValuesGoesBackToValues) {
  sim::Rng rng(5);
  const ArmModel truth = testing::RandomArm(4, &rng);
  BaseFrame frame;
  frame.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()));
  CalibrationProblem::Options options;
  options.estimate_base_frame = true;
  options.initial_frame = frame;
  ArmModel start = truth;
  start.links[0].a += 2.0;
  CalibrationProblem problem(start, MixedData(truth, 30, 0, &rng, &frame), options);
  const std::vector<double> before = problem.Values();
  const double cost_before = problem.Cost(1);
  const ceres::Solver::Summary summary =
      problem.Solve(std::vector<bool>(problem.num_counted(), false), {});
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.message;
  ASSERT_NE(problem.Values(), before);
  problem.SetValues(before);
  EXPECT_EQ(problem.Values(), before);
  EXPECT_EQ(problem.Cost(1), cost_before);
  EXPECT_EQ(problem.CurrentModel().links[0].a, start.links[0].a);
  EXPECT_THROW(problem.SetValues({1.0, 2.0}), std::invalid_argument);
  EXPECT_EQ(problem.Values(), before);
}

}  // namespace
}  // namespace armcal
