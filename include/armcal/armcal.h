// armcal: calibration of articulated-arm coordinate measuring machines and
// other serial arms. Including this header gives the whole public API.
//
// The model is standard Denavit–Hartenberg (kinematics/arm_model.h): joint i
// contributes Rz(q_i + θ_i)·Tz(d_i)·Tx(a_i)·Rx(α_i); the probe tip is
// T_1⋯T_N·(probe_x, probe_y, l). Inside the library angles are radians and
// lengths millimetres; files use degrees (io/ converts).
//
// Measurement software typically needs four things:
//
//   #include <armcal/armcal.h>
//
//   // 1. Load a model (a calibrated_model.yaml carries the covariance of the
//   //    calibrated parameters as well).
//   armcal::ArmModel model = armcal::io::LoadModel("calibrated_model.yaml");
//
//   // 2. The probe position of one pose.
//   double q[6] = {0.1, -0.4, 0.0, 1.2, 0.3, -0.2};              // radians
//   Eigen::Vector3d tip = armcal::ProbePosition(model, q);        // mm
//
//   // 3. Many poses at once: contiguous arrays in and out, no allocation
//   //    per pose (about 4 M poses/s on one core for six joints).
//   armcal::BatchKinematics fk(model);
//   std::vector<double> joints(n * 6), tips(n * 3);               // row-major
//   fk.ProbePositions(joints.data(), n, tips.data());
//
//   // 4. The 3×3 covariance of a probe point (mm²) propagated from the
//   //    parameter covariance: Σ_p = J Σ Jᵀ.
//   armcal::ProbeCovariance uncertainty(model);
//   Eigen::Matrix3d cov = uncertainty.Covariance(q);
//
// Calibrating (calib/calibrator.h):
//
//   armcal::ArmModel nominal = armcal::io::LoadModel("nominal.yaml");
//   armcal::Observations data = armcal::io::LoadPoses("poses.csv", nominal.num_joints());
//   std::string error;
//   auto result = armcal::Calibrate(nominal, nominal, data, {}, &error);
//   if (result) armcal::io::SaveModel(result->model, "calibrated_model.yaml");
//
// Judging it on validation measurements, as armcal_calibrate does
// (eval/evaluation.h): errors before and after, after a best-fit alignment,
// SPAT and lengths, the validation against the calibration's own prediction,
// and the warnings in words:
//
//   armcal::Observations validation = armcal::io::LoadPoses("valid.csv", nominal.num_joints());
//   auto e = armcal::Evaluate(nominal, *result, data, validation, {}, &error);
//   // e->validation_after->rms_3d, e->validation_prediction->ratio, e->warnings
//
// Errors: readers throw armcal::InputError ("file:line:column: message");
// Calibrate returns std::nullopt with the reason. Thread safety is stated in
// each header; in short, value types and const objects may be shared between
// threads, readers (io::CsvReader) and sim::Rng are one per thread, and
// Calibrate may run concurrently on different inputs.
#pragma once

#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/calibrator.h"
#include "armcal/calib/covariance.h"
#include "armcal/data/observations.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/eval/evaluation.h"
#include "armcal/eval/point_uncertainty.h"
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/io/pose_stream.h"
#include "armcal/kinematics/arm_model.h"
#include "armcal/kinematics/batch_kinematics.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/kinematics/probe_covariance.h"
#include "armcal/plan/planner.h"
#include "armcal/version.h"
