// armcal_apply: joint readings to compensated probe coordinates, streamed.
#include <gflags/gflags.h>

#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>

#include "app_common.h"
#include "armcal/io/atomic_file.h"
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/io/number_format.h"
#include "armcal/io/pose_csv.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"

DEFINE_string(model, "", "Model YAML (usually a calibrated_model.yaml).");
DEFINE_string(in, "-", "CSV with columns q1..qN in deg ('-' = stdin); other columns are "
              "kept.");
DEFINE_string(out, "-", "CSV to write ('-' = stdout): the input columns, then x,y,z in mm.");
DEFINE_int32(decimals, 6, "Decimals of the written coordinates (mm).");

namespace {

constexpr char kUsage[] =
    "armcal_apply: convert joint readings into probe coordinates with a model.\n\n"
    "  armcal_apply --model=out/calibrated_model.yaml --in=joints.csv --out=points.csv\n\n"
    "Streams the input row by row (constant memory). Input columns other than\n"
    "q1..qN are copied; existing x,y,z columns are replaced by the computed ones.";

std::string CsvField(const std::string& text) {
  if (text.find_first_of(",\"") == std::string::npos) return text;
  std::string out = "\"";
  for (char c : text) out += (c == '"') ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

int Run() {
  armcal::app::RequireFlag("model", FLAGS_model);
  if (FLAGS_in != "-" && FLAGS_out != "-" && armcal::io::SameFile(FLAGS_in, FLAGS_out)) {
    throw armcal::InputError(FLAGS_out, "refusing to write over the input file");
  }
  if (FLAGS_decimals < 0 || FLAGS_decimals > 15) {
    throw armcal::InputError("", "--decimals must be 0 to 15");
  }
  std::vector<std::string> warnings;
  const armcal::ArmModel model = armcal::io::LoadModel(FLAGS_model, &warnings);
  armcal::io::CsvReader reader(FLAGS_in);
  armcal::io::CsvRecord record;
  if (!reader.Next(&record)) {
    throw armcal::InputError(reader.path(), 1, 0, "empty file: expected a header line");
  }
  const armcal::io::PoseColumns columns = armcal::io::ParsePoseHeader(
      record, reader.path(), model.num_joints(), false, &warnings);
  armcal::app::PrintWarnings("armcal_apply", warnings);
  std::vector<int> kept;
  for (int c = 0; c < columns.num_fields; ++c) {
    if (c != columns.x && c != columns.y && c != columns.z) kept.push_back(c);
  }

  std::unique_ptr<std::ofstream> file;
  std::string temporary;
  std::ostream* out = &std::cout;
  if (FLAGS_out != "-") {
    temporary = FLAGS_out + ".tmp.armcal_apply";
    file = std::make_unique<std::ofstream>(temporary, std::ios::binary | std::ios::trunc);
    if (!*file) throw armcal::InputError(FLAGS_out, "cannot open for writing");
    out = file.get();
  }
  try {
    for (int c : kept) *out << CsvField(columns.names[c]) << ",";
    *out << "x,y,z\n";
    std::vector<double> q(model.num_joints());
    long rows = 0;
    while (reader.Next(&record)) {
      armcal::io::CheckFieldCount(&record, columns, reader.path());
      for (int j = 0; j < model.num_joints(); ++j) {
        q[j] = armcal::DegToRad(
            armcal::io::ParseNumberField(record, columns, columns.joints[j], reader.path()));
      }
      const Eigen::Vector3d p = armcal::ProbePosition(model, q.data());
      for (int c : kept) *out << CsvField(record.fields[c]) << ",";
      *out << armcal::io::FormatFixed(p[0], FLAGS_decimals) << ","
           << armcal::io::FormatFixed(p[1], FLAGS_decimals) << ","
           << armcal::io::FormatFixed(p[2], FLAGS_decimals) << "\n";
      ++rows;
    }
    out->flush();
    if (!*out) throw armcal::InputError(FLAGS_out, "write error");
    if (file) {
      file->close();
      if (std::rename(temporary.c_str(), FLAGS_out.c_str()) != 0) {
        throw armcal::InputError(FLAGS_out, "cannot rename the output into place");
      }
      std::cerr << "armcal_apply: wrote " << rows << " rows to " << FLAGS_out << "\n";
    }
  } catch (...) {
    if (file) std::remove(temporary.c_str());
    throw;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return armcal::app::RunMain("armcal_apply", kUsage, __FILE__, argc, argv, Run);
}
