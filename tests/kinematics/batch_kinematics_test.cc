#include "armcal/kinematics/batch_kinematics.h"

#include <gtest/gtest.h>

#include <thread>

#include "../testing/test_arms.h"
#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {
namespace {

class BatchKinematicsTest : public ::testing::TestWithParam<int> {};

TEST_P(BatchKinematicsTest, AgreesWithTheScalarPath) {
  const int n = GetParam();
  sim::Rng rng(40 + n);
  for (int trial = 0; trial < 20; ++trial) {
    const ArmModel arm = testing::RandomArm(n, &rng);
    const size_t poses = 1000 + trial;  // partial last block
    std::vector<double> q(poses * n), out(poses * 3);
    for (size_t i = 0; i < q.size(); ++i) {
      q[i] = i % 97 == 0 ? rng.Uniform(-1000, 1000) : rng.Uniform(-2 * kPi, 2 * kPi);
    }
    q[5] = 3e5;  // a large reading
    BatchKinematics fk(arm);
    fk.ProbePositions(q.data(), poses, out.data());
    for (size_t i = 0; i < poses; ++i) {
      const Eigen::Vector3d p = ProbePosition(arm, &q[i * n]);
      const Eigen::Vector3d b(out[3 * i], out[3 * i + 1], out[3 * i + 2]);
      ASSERT_EQ(p, b) << "pose " << i << " trial " << trial;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(JointCounts, BatchKinematicsTest, ::testing::Values(1, 6, 7, 12));

TEST(BatchKinematics, ThreadsGiveTheSerialResult) {
  sim::Rng rng(9);
  const ArmModel arm = testing::RandomArm(6, &rng);
  const size_t poses = 40000;
  std::vector<double> q(poses * 6);
  for (double& v : q) v = rng.Uniform(-kPi, kPi);
  const BatchKinematics fk(arm);
  std::vector<double> serial(poses * 3), parallel(poses * 3);
  fk.ProbePositions(q.data(), poses, serial.data());
  std::vector<std::thread> threads;
  const size_t parts = 4, chunk = poses / parts;
  for (size_t t = 0; t < parts; ++t) {
    threads.emplace_back([&, t] {
      for (int repeat = 0; repeat < 5; ++repeat) {
        fk.ProbePositions(&q[t * chunk * 6], chunk, &parallel[t * chunk * 3]);
      }
    });
  }
  // The scalar path and model loading are used concurrently as well.
  threads.emplace_back([&] {
    for (size_t i = 0; i < 1000; ++i) {
      const Eigen::Vector3d p = ProbePosition(arm, &q[i * 6]);
      EXPECT_LT((p - Eigen::Vector3d(serial[3 * i], serial[3 * i + 1], serial[3 * i + 2])).norm(),
                1e-9);
    }
  });
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(serial, parallel);
}

}  // namespace
}  // namespace armcal
