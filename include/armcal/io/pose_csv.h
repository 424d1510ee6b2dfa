// Pose files (CSV, DESIGN.md §2).
//
// The first non-comment line names the columns. q1…qN (degrees, N = the
// model's joints) are required; x,y,z (mm) make a row a reference point; seat
// makes it a seat touch (x,y,z empty or absent); id is kept; sigma or sx,sy,sz
// (mm, > 0) weight the row. Unknown columns produce a warning and are ignored.
// Every error names file:line:column and says what was expected and found.
//
//   std::vector<std::string> warnings;
//   armcal::Observations data = armcal::io::LoadPoses("poses.csv", 6, &warnings);
//
// Thread safety: reentrant; each call uses its own reader.
#pragma once

#include <string>
#include <vector>

#include "armcal/data/observations.h"
#include "armcal/io/text_table.h"

namespace armcal::io {

/// Column positions found in a pose-file header; -1 where absent.
struct PoseColumns {
  std::vector<int> joints;  // q1..qN
  int x = -1, y = -1, z = -1;
  int seat = -1;
  int id = -1;
  int sigma = -1;
  int sx = -1, sy = -1, sz = -1;
  int num_fields = 0;        // header fields, a trailing empty one dropped
  std::vector<int> unknown;  // columns not listed above
  std::vector<std::string> names;

  bool has_xyz() const { return x >= 0; }
};

/// Notices joint readings written in radians where degrees belong: at least
/// three rows, every reading within ±π "degrees", and some joint spanning a
/// degree or more. In degrees such an arm barely moved and cannot be
/// calibrated; in radians it moved, and the file is the mistake.
class RadiansCheck {
 public:
  explicit RadiansCheck(int num_joints);
  /// One row's readings (radians, as read from the file's degrees).
  void Add(const double* joints_rad);
  /// Appends "<path>: every joint reading lies within ±π …" to *warnings
  /// (which may be null) when the readings look like radians.
  void Warn(const std::string& path, std::vector<std::string>* warnings) const;

 private:
  std::vector<double> min_deg_, max_deg_;
  size_t rows_ = 0;
};

/// Reads the header of a pose file for an arm of num_joints joints. With
/// require_positions, x,y,z or seat must be present (calibration input);
/// without, only joints are required (joint readings to convert).
PoseColumns ParsePoseHeader(const CsvRecord& header, const std::string& path, int num_joints,
                            bool require_positions, std::vector<std::string>* warnings);

/// Checks the field count of a data row against the header, dropping one
/// trailing empty field; throws InputError when it does not match.
void CheckFieldCount(CsvRecord* row, const PoseColumns& columns, const std::string& path);

/// The joint reading in field `index` of `row` (degrees in the file), in
/// radians; throws InputError naming path:line:column and the column's
/// header name unless it is a number within ±kMaxAngleDeg.
double ParseJointReading(const CsvRecord& row, const PoseColumns& columns, int index,
                         const std::string& path);

/// The joint readings of one row of a pose file.
struct JointReadings {
  Eigen::VectorXd joints_rad;
  std::string id;    // the row's id, or ""
  std::string seat;  // the row's seat (a seat touch in a pose file), or ""
  SourceLocation source;
};

/// The joint readings of every row of a pose file: q1..qN required (degrees,
/// converted to radians), id and seat kept; positions and sigmas, when
/// present, are not read, other columns warned about. Candidate poses of a plan, or
/// poses already measured.
std::vector<JointReadings> LoadJointReadings(const std::string& path, int num_joints,
                                             std::vector<std::string>* warnings = nullptr);
/// The same from text; `source` names it in errors.
std::vector<JointReadings> ParseJointReadings(const std::string& text, const std::string& source,
                                              int num_joints,
                                              std::vector<std::string>* warnings = nullptr);

/// Loads a whole pose file (angles converted to radians).
Observations LoadPoses(const std::string& path, int num_joints,
                       std::vector<std::string>* warnings = nullptr);

/// The same for CSV text in memory; `source` names it in messages.
Observations ParsePoses(const std::string& text, const std::string& source, int num_joints,
                        std::vector<std::string>* warnings = nullptr);

/// Poses measured or still to be (armcal_plan --existing): LoadPoses's
/// rules, and a file whose header names no x,y,z (a plan.csv) is read too:
/// a row with a seat is a seat touch, any other a reference point still to
/// be measured (position NaN); id and σ as given.
Observations LoadExistingPoses(const std::string& path, int num_joints,
                               std::vector<std::string>* warnings = nullptr);
Observations ParseExistingPoses(const std::string& text, const std::string& source, int num_joints,
                                std::vector<std::string>* warnings = nullptr);

/// The reference points of `rows` that are also in `reference`: the same
/// joint readings and position, to the bit (one measurement in two files, as
/// when the identification file is given for validation; sigmas aside).
/// {line in rows' file, line in reference's file} for each, by line.
std::vector<std::pair<int, int>> FindSharedPoints(const std::vector<ReferencePoint>& reference,
                                                  const std::vector<ReferencePoint>& rows);
/// The same for seat touches: the same joint readings and seat.
std::vector<std::pair<int, int>> FindSharedPoints(const std::vector<SeatTouch>& reference,
                                                  const std::vector<SeatTouch>& rows);

}  // namespace armcal::io
