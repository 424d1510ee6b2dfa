#include "armcal/io/pose_csv.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <functional>
#include <map>
#include <set>

#include "armcal/io/input_error.h"
#include "armcal/io/number_format.h"
#include "armcal/kinematics/parameters.h"

namespace armcal::io {
namespace {

// "q<k>" with k ≥ 1 and no leading zero, or 0.
int JointIndexOf(const std::string& name) {
  if (name.size() < 2 || name[0] != 'q' || name[1] == '0') return 0;
  int value = 0;
  for (size_t i = 1; i < name.size(); ++i) {
    if (name[i] < '0' || name[i] > '9' || value > 1000) return 0;
    value = value * 10 + (name[i] - '0');
  }
  return value;
}

}  // namespace

namespace {

// The PoseColumns field a header name fills, or nullptr (a joint column, or
// an unknown name).
int PoseColumns::*NamedColumn(const std::string& name) {
  static const std::map<std::string, int PoseColumns::*> kNamed = {
      {"x", &PoseColumns::x},       {"y", &PoseColumns::y},   {"z", &PoseColumns::z},
      {"seat", &PoseColumns::seat}, {"id", &PoseColumns::id}, {"sigma", &PoseColumns::sigma},
      {"sx", &PoseColumns::sx},     {"sy", &PoseColumns::sy}, {"sz", &PoseColumns::sz}};
  const auto it = kNamed.find(name);
  return it == kNamed.end() ? nullptr : it->second;
}

// The columns q1..qN, exactly: each missing one is named, with the two
// likely reasons said (a spreadsheet's other separator, names in capitals).
std::vector<int> JointColumns(const std::map<int, int>& joint_columns,
                              const std::vector<std::string>& names, const CsvRecord& header,
                              const std::string& path, int num_joints) {
  for (int k = 1; k <= num_joints; ++k) {
    if (joint_columns.count(k)) continue;
    std::string hint;
    const std::string wanted = "q" + std::to_string(k);
    if (names.size() == 1 && names[0].find_first_of(";\t") != std::string::npos) {
      hint = " (the header is one field: columns are separated by commas, not ';' or tabs)";
    }
    for (const std::string& name : names) {
      std::string lower = name;
      for (char& ch : lower) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
      if (lower == wanted) hint = " (column names are lowercase: found \"" + name + "\")";
    }
    throw InputError(path, header.line, 0,
                     "missing column " + wanted + ": expected joint columns q1..q" +
                         std::to_string(num_joints) + " for the model's " +
                         std::to_string(num_joints) + " joints" + hint);
  }
  const int max_joint = joint_columns.empty() ? 0 : joint_columns.rbegin()->first;
  if (max_joint != num_joints) {
    throw InputError(path, header.line, header.columns[joint_columns.rbegin()->second],
                     "the file has joint columns q1..q" + std::to_string(max_joint) +
                         " but the model has " + std::to_string(num_joints) + " joints");
  }
  std::vector<int> joints;
  for (int k = 1; k <= num_joints; ++k) joints.push_back(joint_columns.at(k));
  return joints;
}

// x, y, z and sx, sy, sz come in threes; sigma or sx,sy,sz; and, where
// positions are required, x,y,z or seat.
void CheckColumnGroups(const PoseColumns& columns, const CsvRecord& header, const std::string& path,
                       bool require_positions) {
  const int xyz_count = (columns.x >= 0) + (columns.y >= 0) + (columns.z >= 0);
  if (xyz_count != 0 && xyz_count != 3) {
    const char* missing = columns.x < 0 ? "x" : columns.y < 0 ? "y" : "z";
    throw InputError(path, header.line, 0,
                     std::string("missing column ") + missing + ": x, y and z go together");
  }
  const int s_count = (columns.sx >= 0) + (columns.sy >= 0) + (columns.sz >= 0);
  if (s_count != 0 && s_count != 3) {
    const char* missing = columns.sx < 0 ? "sx" : columns.sy < 0 ? "sy" : "sz";
    throw InputError(path, header.line, 0,
                     std::string("missing column ") + missing + ": sx, sy and sz go together");
  }
  if (s_count == 3 && columns.sigma >= 0) {
    throw InputError(path, header.line, header.columns[columns.sigma],
                     "give either sigma or sx,sy,sz, not both");
  }
  if (require_positions && xyz_count == 0 && columns.seat < 0) {
    throw InputError(path, header.line, 0,
                     "expected columns x,y,z (reference points) or seat (seat "
                     "touches), found neither");
  }
}

// Twenty names say what was meant; a file with thousands of extra columns
// would otherwise print a warning of megabytes.
std::string UnknownColumnsWarning(const PoseColumns& columns, const CsvRecord& header,
                                  const std::string& path) {
  constexpr size_t kNamesShown = 20;
  std::string list;
  for (size_t k = 0; k < std::min(columns.unknown.size(), kNamesShown); ++k) {
    list += (k ? ", " : "") + columns.names[columns.unknown[k]];
  }
  if (columns.unknown.size() > kNamesShown) {
    list += " and " + std::to_string(columns.unknown.size() - kNamesShown) + " more";
  }
  return path + ":" + std::to_string(header.line) + ": unknown column" +
         (columns.unknown.size() > 1 ? "s " : " ") + list + " (ignored)";
}

}  // namespace

PoseColumns ParsePoseHeader(const CsvRecord& header, const std::string& path, int num_joints,
                            bool require_positions, std::vector<std::string>* warnings) {
  PoseColumns columns;
  columns.names = header.fields;
  if (columns.names.size() > 1 && columns.names.back().empty()) columns.names.pop_back();
  const std::vector<std::string>& names = columns.names;
  columns.num_fields = static_cast<int>(names.size());

  if (std::all_of(names.begin(), names.end(),
                  [](const std::string& name) { return ParseFiniteDouble(name).has_value(); })) {
    throw InputError(path, header.line, header.columns[0],
                     "expected a header line naming the columns (q1..q" +
                         std::to_string(num_joints) + ", x, y, z or seat), found numbers");
  }
  std::map<std::string, int> position;
  std::map<int, int> joint_columns;  // joint index → column
  for (int c = 0; c < columns.num_fields; ++c) {
    const std::string& name = names[c];
    if (name.empty()) {
      throw InputError(path, header.line, header.columns[c],
                       "column " + std::to_string(c + 1) + " has no name");
    }
    auto [it, inserted] = position.emplace(name, c);
    if (!inserted) {
      throw InputError(
          path, header.line, header.columns[c],
          "duplicate column \"" + name + "\" (also column " + std::to_string(it->second + 1) + ")");
    }
    if (int k = JointIndexOf(name)) {
      joint_columns[k] = c;
    } else if (int PoseColumns::*field = NamedColumn(name)) {
      columns.*field = c;
    } else {
      columns.unknown.push_back(c);
    }
  }
  columns.joints = JointColumns(joint_columns, names, header, path, num_joints);
  CheckColumnGroups(columns, header, path, require_positions);
  if (warnings && !columns.unknown.empty()) {
    warnings->push_back(UnknownColumnsWarning(columns, header, path));
  }
  return columns;
}

namespace {

// A row with no decimal point in which two neighbouring fields read as one
// number with a decimal comma ("12,5"): an integer, then digits only.
bool HasSplitDecimal(const std::vector<std::string>& fields) {
  auto digits = [](const std::string& f, size_t from) {
    return f.size() > from && f.find_first_not_of("0123456789", from) == std::string::npos;
  };
  for (const std::string& f : fields) {
    if (f.find('.') != std::string::npos) return false;
  }
  for (size_t k = 1; k < fields.size(); ++k) {
    const std::string& a = fields[k - 1];
    if (digits(a, !a.empty() && a[0] == '-' ? 1 : 0) && digits(fields[k], 0)) return true;
  }
  return false;
}

}  // namespace

void CheckFieldCount(CsvRecord* row, const PoseColumns& columns, const std::string& path) {
  if (static_cast<int>(row->fields.size()) == columns.num_fields + 1 &&
      row->fields.back().empty()) {
    row->fields.pop_back();
    row->columns.pop_back();
  }
  const int n = static_cast<int>(row->fields.size());
  if (n != columns.num_fields) {
    const int column = n > columns.num_fields ? row->columns[columns.num_fields] : 0;
    throw InputError(path, row->line, column,
                     "expected " + std::to_string(columns.num_fields) +
                         " fields as in the header, found " + std::to_string(n) +
                         (n > columns.num_fields && HasSplitDecimal(row->fields)
                              ? " (decimal commas? Numbers take a point: 12.5, not 12,5)"
                              : ""));
  }
}

namespace {

struct RowParser {
  const PoseColumns& columns;
  const std::string& path;
  const CsvRecord& row;

  [[noreturn]] void Fail(int c, const std::string& message) const {
    throw InputError(path, row.line, row.columns[c], "column " + columns.names[c] + ": " + message);
  }

  double Number(int c) const {
    const std::string& text = row.fields[c];
    auto value = ParseFiniteDouble(text);
    if (value) return *value;
    if (text.empty()) Fail(c, "expected a number, got an empty field");
    Fail(c, "expected a finite number, got " + QuoteForMessage(text));
  }

  // A seat name or an id: they appear in messages and reports, one line each.
  const std::string& Name(int c) const {
    const std::string& name = row.fields[c];
    if (HasControlBytes(name)) Fail(c, QuoteForMessage(name) + " holds a control character");
    return name;
  }

  double Coordinate(int c) const {
    const double x = Number(c);
    if (!IsLengthMm(x)) {
      Fail(c, std::string("expected a coordinate ") + kLengthMmRange + ", got " + row.fields[c]);
    }
    return x;
  }

  // In radians, from the file's degrees.
  double JointReading(int c) const {
    const double q = Number(c);
    if (!IsAngleDeg(q)) {
      Fail(c, std::string("expected a joint reading ") + kAngleDegRange + ", got " + row.fields[c]);
    }
    return DegToRad(q);
  }

  double Sigma(int c) const {
    const double s = Number(c);
    if (!(s > 0.0)) Fail(c, "expected a standard deviation > 0 mm, got " + row.fields[c]);
    if (!IsSigmaMm(s)) {
      Fail(c, std::string("expected a standard deviation of ") + kSigmaMmRange + ", got " +
                  row.fields[c]);
    }
    return s;
  }
};

}  // namespace

double ParseJointReading(const CsvRecord& row, const PoseColumns& columns, int index,
                         const std::string& path) {
  return RowParser{columns, path, row}.JointReading(index);
}

namespace {

// positions_optional: in a file without x,y,z columns (a plan.csv) a row
// without a seat is a reference point still to be measured (position NaN).
Observations ReadPoses(CsvReader& reader, int num_joints, std::vector<std::string>* warnings,
                       size_t size_hint, bool positions_optional = false);

size_t FileSize(const std::string& path) {
  std::error_code error;
  const std::uintmax_t bytes = path == "-" ? 0 : std::filesystem::file_size(path, error);
  return error ? 0 : static_cast<size_t>(bytes);
}

}  // namespace

Observations LoadPoses(const std::string& path, int num_joints,
                       std::vector<std::string>* warnings) {
  CsvReader reader(path);
  // The file's size estimates the rows, so that the pose vectors are
  // allocated once (growing them copies every pose and touches fresh memory).
  return ReadPoses(reader, num_joints, warnings, FileSize(path));
}

Observations LoadExistingPoses(const std::string& path, int num_joints,
                               std::vector<std::string>* warnings) {
  CsvReader reader(path);
  return ReadPoses(reader, num_joints, warnings, FileSize(path), true);
}

Observations ParseExistingPoses(const std::string& text, const std::string& source, int num_joints,
                                std::vector<std::string>* warnings) {
  CsvReader reader = CsvReader::FromText(text, source);
  return ReadPoses(reader, num_joints, warnings, text.size(), true);
}

RadiansCheck::RadiansCheck(int num_joints)
    : min_deg_(num_joints, INFINITY), max_deg_(num_joints, -INFINITY) {}

void RadiansCheck::Add(const double* joints_rad) {
  for (size_t j = 0; j < min_deg_.size(); ++j) {
    const double q = RadToDeg(joints_rad[j]);
    min_deg_[j] = std::min(min_deg_[j], q);
    max_deg_[j] = std::max(max_deg_[j], q);
  }
  ++rows_;
}

void RadiansCheck::Warn(const std::string& path, std::vector<std::string>* warnings) const {
  if (rows_ < 3 || !warnings) return;
  double largest = 0.0, widest = 0.0;
  int widest_joint = 0;
  for (size_t j = 0; j < min_deg_.size(); ++j) {
    largest = std::max({largest, std::abs(min_deg_[j]), std::abs(max_deg_[j])});
    if (max_deg_[j] - min_deg_[j] > widest) {
      widest = max_deg_[j] - min_deg_[j];
      widest_joint = static_cast<int>(j);
    }
  }
  // The file's own digits can round π up by a little.
  if (largest > kPi + 1e-6 || widest < 1.0) return;
  warnings->push_back(path + ": every joint reading lies within ±π (the largest |q| is " +
                      FormatPrintf("%.4f", largest) + "), yet q" +
                      std::to_string(widest_joint + 1) + " spans " + FormatPrintf("%.3g", widest) +
                      ": radians? Joint readings are in degrees (multiply radians by 180/π)");
}

namespace {

std::vector<JointReadings> ReadJointReadings(CsvReader& reader, int num_joints,
                                             std::vector<std::string>* warnings) {
  const std::string& path = reader.path();
  CsvRecord record;
  if (!reader.Next(&record)) {
    throw InputError(path, 1, 0,
                     "empty file: expected a header line naming the columns (q1..q" +
                         std::to_string(num_joints) + ")");
  }
  const PoseColumns columns = ParsePoseHeader(record, path, num_joints, false, warnings);
  const int header_line = record.line;
  std::vector<JointReadings> rows;
  RadiansCheck radians(num_joints);
  while (reader.Next(&record)) {
    CheckFieldCount(&record, columns, path);
    const RowParser parse{columns, path, record};
    JointReadings row;
    row.joints_rad.resize(num_joints);
    for (int j = 0; j < num_joints; ++j) {
      row.joints_rad[j] = parse.JointReading(columns.joints[j]);
    }
    if (columns.id >= 0) row.id = parse.Name(columns.id);
    if (columns.seat >= 0) row.seat = parse.Name(columns.seat);
    row.source = {path, record.line};
    radians.Add(row.joints_rad.data());
    rows.push_back(std::move(row));
  }
  if (rows.empty()) throw InputError(path, header_line, 0, "no data rows after the header");
  radians.Warn(path, warnings);
  return rows;
}

}  // namespace

std::vector<JointReadings> LoadJointReadings(const std::string& path, int num_joints,
                                             std::vector<std::string>* warnings) {
  CsvReader reader(path);
  return ReadJointReadings(reader, num_joints, warnings);
}

std::vector<JointReadings> ParseJointReadings(const std::string& text, const std::string& source,
                                              int num_joints, std::vector<std::string>* warnings) {
  CsvReader reader = CsvReader::FromText(text, source);
  return ReadJointReadings(reader, num_joints, warnings);
}

Observations ParsePoses(const std::string& text, const std::string& source, int num_joints,
                        std::vector<std::string>* warnings) {
  CsvReader reader = CsvReader::FromText(text, source);
  return ReadPoses(reader, num_joints, warnings, text.size());
}

namespace {

// Rows that repeat an earlier row in every value but the id are copies (two
// measurements of one pose differ in their digits), which would count twice.
// Rows are sorted by a hash of their values; equal hashes are compared.
const std::string& SeatOf(const ReferencePoint&) {
  static const std::string none;
  return none;
}
const std::string& SeatOf(const SeatTouch& touch) { return touch.seat; }
// Planned rows have no position (NaN, which compares unequal): zeros.
Eigen::Vector3d PositionOf(const ReferencePoint& p) {
  return p.position_mm.array().isNaN().select(0.0, p.position_mm);
}
Eigen::Vector3d PositionOf(const SeatTouch&) { return Eigen::Vector3d::Zero(); }

// The same measurement: joint readings, seat and position.
template <typename Row>
bool SameMeasurement(const Row& a, const Row& b) {
  return a.joints_rad == b.joints_rad && SeatOf(a) == SeatOf(b) &&
         PositionOf(a).cwiseEqual(PositionOf(b)).all();
}

// The same values but the id: the measurement and its sigmas.
template <typename Row>
bool SameValues(const Row& a, const Row& b) {
  return SameMeasurement(a, b) && a.sigma_mm == b.sigma_mm && a.has_sigma == b.has_sigma;
}

void MixHash(double value, uint64_t* hash) {
  uint64_t bits;
  std::memcpy(&bits, &value, sizeof(bits));
  *hash = (*hash ^ bits) * 0x100000001B3ULL;  // FNV-1a's prime, a word at a time
}

// A hash of the measurement: joint readings, seat and position; with
// `with_sigma`, the sigmas too.
template <typename Row>
uint64_t RowHash(const Row& row, bool with_sigma) {
  uint64_t hash = std::hash<std::string>()(SeatOf(row));
  for (double q : row.joints_rad) MixHash(q, &hash);
  for (double v : PositionOf(row)) MixHash(v, &hash);
  if (with_sigma) {
    for (double v : row.sigma_mm) MixHash(v, &hash);
  }
  return hash;
}

// Rows sorted by RowHash: {hash, index}.
template <typename Row>
std::vector<std::pair<uint64_t, size_t>> SortedByHash(const std::vector<Row>& rows,
                                                      bool with_sigma) {
  std::vector<std::pair<uint64_t, size_t>> keyed(rows.size());
  for (size_t i = 0; i < rows.size(); ++i) keyed[i] = {RowHash(rows[i], with_sigma), i};
  std::sort(keyed.begin(), keyed.end());
  return keyed;
}

// Appends {line, earlier line} for each row that repeats an earlier one.
template <typename Row>
void FindRepeatedRows(const std::vector<Row>& rows, std::vector<std::pair<int, int>>* repeats) {
  const std::vector<std::pair<uint64_t, size_t>> keyed = SortedByHash(rows, true);
  for (size_t k = 1; k < keyed.size(); ++k) {
    const Row& earlier = rows[keyed[k - 1].second];
    const Row& row = rows[keyed[k].second];
    if (keyed[k].first == keyed[k - 1].first && SameValues(earlier, row)) {
      repeats->emplace_back(row.source.line, earlier.source.line);
    }
  }
}

// One warning for all repeated rows, or none.
void WarnRepeatedRows(const Observations& data, const std::string& path,
                      std::vector<std::string>* warnings) {
  if (!warnings) return;
  std::vector<std::pair<int, int>> repeats;
  FindRepeatedRows(data.points, &repeats);
  FindRepeatedRows(data.seat_touches, &repeats);
  if (repeats.empty()) return;
  std::sort(repeats.begin(), repeats.end());
  std::string list;
  for (size_t k = 0; k < std::min<size_t>(3, repeats.size()); ++k) {
    list += (k ? ", line " : "line ") + std::to_string(repeats[k].first) + " repeats line " +
            std::to_string(repeats[k].second);
  }
  if (repeats.size() > 3) list += ", …";
  warnings->push_back(path + ": " + std::to_string(repeats.size()) +
                      (repeats.size() == 1 ? " row repeats" : " rows repeat") +
                      " an earlier row in every value but the id (" + list +
                      "): each counts as another measurement of its pose; remove copies");
}

// Allocates the pose vectors once, for rows of about the length of `first`
// (its fields and separators), at most one per 8 bytes: growing them copies
// every pose and touches fresh memory.
void ReserveRows(const CsvRecord& first, const PoseColumns& columns, size_t size_hint,
                 Observations* data) {
  if (size_hint == 0) return;
  size_t length = first.fields.size();
  for (const std::string& f : first.fields) length += f.size();
  const size_t rows = size_hint / std::max<size_t>(8, length) + 1;
  if (columns.seat >= 0 && !first.fields[columns.seat].empty()) {
    data->seat_touches.reserve(rows);
  } else {
    data->points.reserve(rows);
  }
}

// Reads the data rows of one file into `data`: each a reference point or a
// seat touch.
struct PoseRowReader {
  const PoseColumns& columns;
  const std::string& path;
  bool planned;  // rows without a seat are points still to be measured
  Observations* data;
  RadiansCheck* radians;
  std::set<std::string> seat_names;

  void Read(CsvRecord* record) {
    CheckFieldCount(record, columns, path);
    const RowParser parse{columns, path, *record};
    Eigen::VectorXd q(data->num_joints);
    for (int j = 0; j < data->num_joints; ++j) q[j] = parse.JointReading(columns.joints[j]);
    radians->Add(q.data());
    Eigen::Vector3d sigma(1.0, 1.0, 1.0);
    bool has_sigma = false;
    if (columns.sigma >= 0) {
      sigma.setConstant(parse.Sigma(columns.sigma));
      has_sigma = true;
    } else if (columns.sx >= 0) {
      sigma = {parse.Sigma(columns.sx), parse.Sigma(columns.sy), parse.Sigma(columns.sz)};
      has_sigma = true;
    }
    const std::string id = columns.id >= 0 ? parse.Name(columns.id) : "";
    const SourceLocation source{path, record->line};
    const std::vector<std::string>& fields = record->fields;
    int filled = 0;
    if (columns.has_xyz()) {
      filled = !fields[columns.x].empty() + !fields[columns.y].empty() + !fields[columns.z].empty();
    }
    const bool has_seat = columns.seat >= 0 && !fields[columns.seat].empty();
    if (filled == 3 || (planned && !has_seat)) {
      if (has_seat) {
        parse.Fail(columns.seat,
                   "a row is either a reference point (x,y,z) or a seat touch "
                   "(seat), not both");
      }
      const Eigen::Vector3d position =
          planned ? Eigen::Vector3d::Constant(NAN)
                  : Eigen::Vector3d(parse.Coordinate(columns.x), parse.Coordinate(columns.y),
                                    parse.Coordinate(columns.z));
      data->points.push_back({std::move(q), position, sigma, has_sigma, id, source});
    } else if (filled == 0 && has_seat) {
      const std::string& seat = parse.Name(columns.seat);
      if (seat_names.insert(seat).second && seat_names.size() > kMaxSeats) {
        parse.Fail(columns.seat, "seat \"" + seat + "\" is one more than the " +
                                     std::to_string(kMaxSeats) +
                                     " seats a calibration takes (each adds three unknowns to "
                                     "dense analyses: 200 take seconds, 2,000 hours)");
      }
      data->seat_touches.push_back({std::move(q), seat, sigma, has_sigma, id, source});
    } else if (filled == 0) {
      const int c = columns.has_xyz() ? columns.x : columns.seat;
      parse.Fail(c, columns.seat >= 0 ? "expected x,y,z or a seat name, found neither"
                                      : "expected a number, got an empty field");
    } else {
      for (int c : {columns.x, columns.y, columns.z}) {
        if (fields[c].empty())
          parse.Fail(c, "expected a number, got an empty field (x, y and z go together)");
      }
    }
  }
};

Observations ReadPoses(CsvReader& reader, int num_joints, std::vector<std::string>* warnings,
                       size_t size_hint, bool positions_optional) {
  CsvRecord record;
  if (!reader.Next(&record)) {
    throw InputError(reader.path(), 1, 0,
                     "empty file: expected a header line naming the columns "
                     "(q1..q" +
                         std::to_string(num_joints) + ", x, y, z)");
  }
  const PoseColumns columns =
      ParsePoseHeader(record, reader.path(), num_joints, !positions_optional, warnings);
  const int header_line = record.line;
  Observations data;
  data.num_joints = num_joints;
  RadiansCheck radians(num_joints);
  // Still to be measured (a plan.csv): rows without a seat are reference
  // points without positions.
  PoseRowReader rows{columns, reader.path(), positions_optional && !columns.has_xyz(),
                     &data,   &radians,      {}};
  for (bool first = true; reader.Next(&record); first = false) {
    if (first) ReserveRows(record, columns, size_hint, &data);
    rows.Read(&record);
  }
  if (data.num_poses() == 0) {
    throw InputError(reader.path(), header_line, 0, "no data rows after the header");
  }
  WarnRepeatedRows(data, reader.path(), warnings);
  radians.Warn(reader.path(), warnings);
  return data;
}

}  // namespace

namespace {

template <typename Row>
std::vector<std::pair<int, int>> FindShared(const std::vector<Row>& reference,
                                            const std::vector<Row>& rows) {
  const std::vector<std::pair<uint64_t, size_t>> keyed = SortedByHash(reference, false);
  std::vector<std::pair<int, int>> shared;
  for (const Row& row : rows) {
    const uint64_t hash = RowHash(row, false);
    auto it = std::lower_bound(keyed.begin(), keyed.end(), std::make_pair(hash, size_t{0}));
    for (; it != keyed.end() && it->first == hash; ++it) {
      const Row& match = reference[it->second];
      if (SameMeasurement(match, row)) {
        shared.emplace_back(row.source.line, match.source.line);
        break;
      }
    }
  }
  return shared;
}

}  // namespace

std::vector<std::pair<int, int>> FindSharedPoints(const std::vector<ReferencePoint>& reference,
                                                  const std::vector<ReferencePoint>& rows) {
  return FindShared(reference, rows);
}

std::vector<std::pair<int, int>> FindSharedPoints(const std::vector<SeatTouch>& reference,
                                                  const std::vector<SeatTouch>& rows) {
  return FindShared(reference, rows);
}

}  // namespace armcal::io
