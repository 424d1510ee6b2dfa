// The calibration problem's own evaluation and solver: analytic Jacobian
// against central differences, the streamed QR against a dense one, the
// Ceres adapter against the native evaluation, the native Levenberg–Marquardt
// against ceres::Solve, and thread-count independence bit for bit.
#include <gtest/gtest.h>

#include <Eigen/QR>
#include <Eigen/SVD>

#include "../testing/seed_data.h"
#include "../testing/test_arms.h"
#include "armcal/calib/frame_manifold.h"
#include "armcal/calib/problem_builder.h"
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
      perturbed.Evaluate(nullptr, &side[s], 1);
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
  problem.Evaluate(nullptr, &r, 1);
  for (size_t k = 0; k < data.points.size(); ++k) {
    const ReferencePoint& p = data.points[k];
    const Eigen::Vector3d sigma = p.has_sigma ? p.sigma_mm : Eigen::Vector3d::Constant(0.25);
    const Eigen::Vector3d expected =
        (ProbePosition(arm, p.joints_rad.data()) - p.position_mm).cwiseQuotient(sigma);
    EXPECT_LT((r.segment<3>(3 * k) - expected).norm(), 1e-9 * (1 + expected.norm())) << k;
  }
}

TEST(CalibrationProblem, AnalyticJacobianMatchesCentralDifferences) {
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
    problem.Evaluate(&analytic, nullptr, 1);
    const Eigen::MatrixXd numeric = NumericJacobian(arm, data, options);
    for (int c = 0; c < analytic.cols(); ++c) {
      const double scale = 1.0 + numeric.col(c).cwiseAbs().maxCoeff();
      EXPECT_LT((analytic.col(c) - numeric.col(c)).cwiseAbs().maxCoeff(), 2e-5 * scale)
          << (framed ? "framed " : "") << problem.entries()[problem.counted()[c]].name;
    }
  }
}

TEST(CalibrationProblem, CeresAdapterEvaluatesTheSameJacobian) {
  sim::Rng rng(7);
  const ArmModel arm = testing::RandomArm(6, &rng);
  BaseFrame frame;
  frame.rotation =
      Eigen::Quaterniond(Eigen::AngleAxisd(-1.1, Eigen::Vector3d(0, 1, 1).normalized()));
  const Observations data = MixedData(arm, 8, 6, &rng, &frame);
  CalibrationProblem::Options options;
  options.estimate_base_frame = true;
  options.initial_frame = frame;
  CalibrationProblem problem(arm, data, options);
  problem.SetLoss(LossType::kCauchy, 0.5);
  Eigen::MatrixXd native;
  Eigen::VectorXd native_r;
  problem.EvaluateRobust(&native, &native_r, 1);
  const std::unique_ptr<ceres::Problem> ceres_problem =
      problem.BuildMaskedProblem(std::vector<bool>(problem.num_counted(), false));
  ceres::Problem::EvaluateOptions eval;
  eval.parameter_blocks = problem.BlockPointers();
  ceres::CRSMatrix crs;
  std::vector<double> r;
  double cost = 0;
  ASSERT_TRUE(ceres_problem->Evaluate(eval, &cost, &r, nullptr, &crs));
  ASSERT_EQ(crs.num_cols, problem.num_counted());
  Eigen::MatrixXd dense = Eigen::MatrixXd::Zero(crs.num_rows, crs.num_cols);
  for (int row = 0; row < crs.num_rows; ++row) {
    for (int i = crs.rows[row]; i < crs.rows[row + 1]; ++i) dense(row, crs.cols[i]) = crs.values[i];
  }
  EXPECT_LT((dense - native).cwiseAbs().maxCoeff(), 1e-9 * (1 + native.cwiseAbs().maxCoeff()));
  EXPECT_LT((Eigen::Map<Eigen::VectorXd>(r.data(), r.size()) - native_r).norm(),
            1e-9 * (1 + native_r.norm()));
  EXPECT_NEAR(cost, problem.Cost(1), 1e-9 * cost);
}

TEST(CalibrationProblem, StreamedQrMatchesTheDenseJacobian) {
  sim::Rng rng(11);
  const ArmModel arm = testing::RandomArm(6, &rng);
  // Several chunks of poses plus the lengths.
  const Observations data = MixedData(arm, 2000, 700, &rng);
  const CalibrationProblem problem(arm, data, {});
  Eigen::MatrixXd jacobian;
  problem.Evaluate(&jacobian, nullptr, 1);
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

TEST(CalibrationProblem, EveryResultIsTheSameForAnyThreadCount) {
  sim::Rng rng(13);
  const ArmModel truth = testing::RandomArm(6, &rng);
  const Observations data = MixedData(truth, 3000, 0, &rng);
  ArmModel start = truth;
  for (DhLink& link : start.links) {
    link.d += 0.5;
    link.alpha += 0.002;
  }
  std::vector<double> values[3];
  for (int threads : {1, 2, 3}) {
    CalibrationProblem problem(start, data, {});
    problem.SetLoss(LossType::kHuber, 1.0);
    std::vector<bool> held(problem.num_counted(), false);
    held[problem.num_counted() - 1] = true;  // l
    held[4 * 5] = held[4 * 5 + 3] = true;    // theta6, alpha6
    SolverOptions solver_options;
    solver_options.num_threads = threads;
    const SolverSummary summary = problem.Solve(held, solver_options);
    EXPECT_EQ(summary.termination, "CONVERGENCE") << summary.message;
    values[threads - 1] = problem.Values();
    values[threads - 1].push_back(problem.Cost(threads));
    const JacobianFactor f = problem.Factor(true, threads);
    values[threads - 1].insert(values[threads - 1].end(), f.r.data(), f.r.data() + f.r.size());
  }
  EXPECT_EQ(values[0], values[1]);  // bit for bit
  EXPECT_EQ(values[0], values[2]);
}

TEST(CalibrationProblem, LevenbergMarquardtAgreesWithCeresSolve) {
  const ArmModel nominal = io::LoadModel(SourcePath("config/gao2016_nominal.yaml"));
  const Observations data =
      io::LoadPoses(SourcePath("datasets/gao2016_sim/ident_50.csv"), nominal.num_joints());
  CalibrationProblem native(nominal, data, {});
  CalibrationProblem reference(nominal, data, {});
  std::vector<bool> held(native.num_counted(), false);
  held[4 * 5] = held[4 * 5 + 3] = true;  // theta6, alpha6: the seed's couplings
  const SolverSummary summary = native.Solve(held, {});
  EXPECT_EQ(summary.termination, "CONVERGENCE") << summary.message;
  EXPECT_LT(summary.iterations, 20);
  EXPECT_LT(summary.final_cost, 0.01 * summary.initial_cost);  // 76 → 0.17
  const std::unique_ptr<ceres::Problem> problem = reference.BuildMaskedProblem(held);
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.function_tolerance = 1e-15;
  options.gradient_tolerance = 1e-15;
  options.parameter_tolerance = 1e-13;
  options.max_num_iterations = 200;
  ceres::Solver::Summary ceres_summary;
  ceres::Solve(options, problem.get(), &ceres_summary);
  ASSERT_TRUE(ceres_summary.IsSolutionUsable());
  EXPECT_NEAR(summary.final_cost, ceres_summary.final_cost, 1e-9 * ceres_summary.final_cost);
  const Eigen::VectorXd a = native.CountedValues(), b = reference.CountedValues();
  for (int k = 0; k < a.size(); ++k) {
    EXPECT_NEAR(a[k], b[k], 1e-7 * (1 + std::abs(b[k])))
        << native.entries()[native.counted()[k]].name;
  }
}

}  // namespace
}  // namespace armcal
