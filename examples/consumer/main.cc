// Converts joint readings (degrees, one pose per line on stdin, N numbers
// separated by blanks) into probe coordinates with a calibrated model, and
// prints the 1-σ uncertainty when the model carries a covariance.
//
//   armcal_consumer calibrated_model.yaml < joints.txt
#include <armcal/armcal.h>

#include <iostream>
#include <sstream>
#include <vector>

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: armcal_consumer MODEL.yaml < joints.txt\n";
    return 1;
  }
  try {
    const armcal::ArmModel model = armcal::io::LoadModel(argv[1]);
    const int n = model.num_joints();
    std::vector<double> joints;  // all poses, radians, row-major
    std::string line;
    while (std::getline(std::cin, line)) {
      std::istringstream fields(line);
      double deg;
      int count = 0;
      while (fields >> deg) {
        joints.push_back(armcal::DegToRad(deg));
        ++count;
      }
      if (count != n) {
        std::cerr << "armcal_consumer: expected " << n << " readings per line\n";
        return 1;
      }
    }
    const size_t poses = joints.size() / n;
    std::vector<double> tips(3 * poses);
    armcal::BatchKinematics(model).ProbePositions(joints.data(), poses, tips.data());
    for (size_t i = 0; i < poses; ++i) {
      std::cout << tips[3 * i] << " " << tips[3 * i + 1] << " " << tips[3 * i + 2];
      if (model.covariance) {
        const Eigen::Matrix3d cov = armcal::ProbeCovariance(model).Covariance(&joints[i * n]);
        std::cout << " ± " << std::sqrt(cov.trace());
      }
      std::cout << "\n";
    }
  } catch (const std::exception& e) {
    std::cerr << "armcal_consumer: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
