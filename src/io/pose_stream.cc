#include "armcal/io/pose_stream.h"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <optional>

#include "armcal/io/atomic_file.h"
#include "armcal/io/input_error.h"
#include "armcal/io/number_format.h"
#include "armcal/io/pose_csv.h"
#include "armcal/io/text_table.h"
#include "armcal/kinematics/batch_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/kinematics/probe_covariance.h"
#include "common/parallel.h"

namespace armcal::io {
namespace {

constexpr size_t kChunk = 4096;

// stdout, or an OutputFile (a temporary renamed by Commit, or a device or
// pipe written in place).
class Output {
 public:
  explicit Output(const std::string& path) {
    if (path != "-") file_ = std::make_unique<OutputFile>(path);
  }
  void Write(const std::string& data) {
    if (file_) {
      file_->Write(data);
    } else if (std::fwrite(data.data(), 1, data.size(), stdout) != data.size()) {
      throw InputError("<stdout>", std::string("write error: ") + std::strerror(errno));
    }
  }
  void Commit() {
    if (file_) {
      file_->Commit();
    } else if (std::fflush(stdout) != 0) {
      throw InputError("<stdout>", std::string("write error: ") + std::strerror(errno));
    }
  }

 private:
  std::unique_ptr<OutputFile> file_;
};

}  // namespace

PoseStreamSummary ConvertPoseStream(const ArmModel& model, const std::string& in_path,
                                    const std::string& out_path, const PoseStreamOptions& options) {
  PoseStreamSummary summary;
  std::optional<ProbeCovariance> uncertainty;
  if (options.with_sigma) {
    if (!model.covariance) {
      throw InputError("",
                       "sx,sy,sz need a model with a covariance: use the "
                       "calibrated_model.yaml written by armcal_calibrate");
    }
    uncertainty.emplace(model);
  }
  const BatchKinematics fk(model);
  const int nj = model.num_joints();
  CsvReader reader(in_path);
  CsvRecord record;
  if (!reader.Next(&record)) {
    throw InputError(reader.path(), 1, 0,
                     "empty file: expected a header line naming q1..q" + std::to_string(nj));
  }
  const PoseColumns columns = ParsePoseHeader(record, reader.path(), nj, false, &summary.warnings);
  std::vector<int> kept;
  for (int c = 0; c < columns.num_fields; ++c) {
    if (c != columns.x && c != columns.y && c != columns.z && c != columns.sx && c != columns.sy &&
        c != columns.sz) {
      kept.push_back(c);
    }
  }
  Output out(out_path);
  std::string buffer;
  for (int c : kept) {
    AppendCsvField(columns.names[c], &buffer);
    buffer += ',';
  }
  buffer += options.with_sigma ? "x,y,z,sx,sy,sz\n" : "x,y,z\n";

  std::vector<double> joints(kChunk * nj), positions(kChunk * 3), sigmas(kChunk * 3);
  std::vector<std::string> prefixes(kChunk);
  size_t in_chunk = 0;
  char number[400];
  auto append = [&](double value, char separator) {
    buffer.append(number, AppendFixed(value, options.decimals, number, number + sizeof(number)));
    buffer += separator;
  };
  auto flush = [&] {
    fk.ProbePositions(joints.data(), in_chunk, positions.data());
    if (options.with_sigma) {
      internal::ForEachShare(in_chunk, options.num_threads, [&](size_t begin, size_t end) {
        for (size_t r = begin; r < end; ++r) {
          const Eigen::Matrix3d cov = uncertainty->Covariance(&joints[r * nj]);
          for (int k = 0; k < 3; ++k) sigmas[3 * r + k] = std::sqrt(std::max(0.0, cov(k, k)));
        }
      });
    }
    for (size_t r = 0; r < in_chunk; ++r) {
      buffer += prefixes[r];
      append(positions[3 * r], ',');
      append(positions[3 * r + 1], ',');
      append(positions[3 * r + 2], options.with_sigma ? ',' : '\n');
      if (options.with_sigma) {
        for (int k = 0; k < 3; ++k) append(sigmas[3 * r + k], k < 2 ? ',' : '\n');
      }
    }
    out.Write(buffer);
    buffer.clear();
    summary.rows += in_chunk;
    in_chunk = 0;
    if (options.progress) options.progress(summary.rows);
  };
  RadiansCheck radians(nj);
  while (reader.Next(&record)) {
    try {
      CheckFieldCount(&record, columns, reader.path());
      for (int j = 0; j < nj; ++j) {
        joints[in_chunk * nj + j] =
            ParseJointReading(record, columns, columns.joints[j], reader.path());
      }
    } catch (const InputError& e) {
      if (!options.skip_bad_rows) throw;
      if (summary.bad_rows++ == 0) summary.first_bad_row = e.what();
      continue;
    }
    radians.Add(&joints[in_chunk * nj]);
    std::string& prefix = prefixes[in_chunk];
    prefix.clear();
    for (int c : kept) {
      AppendCsvField(record.fields[c], &prefix);
      prefix += ',';
    }
    if (++in_chunk == kChunk) flush();
  }
  flush();
  out.Commit();
  radians.Warn(reader.path(), &summary.warnings);
  return summary;
}

}  // namespace armcal::io
