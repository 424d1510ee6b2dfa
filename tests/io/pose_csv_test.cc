#include "armcal/io/pose_csv.h"

#include <gtest/gtest.h>

#include "../testing/temp_files.h"
#include "armcal/io/input_error.h"
#include "armcal/io/text_table.h"
#include "armcal/kinematics/parameters.h"

namespace armcal {
namespace {

class PoseCsv : public ::testing::Test {
 protected:
  Observations Load(const std::string& text, int joints = 2,
                    std::vector<std::string>* warnings = nullptr) {
    return io::LoadPoses(dir_.Write("p.csv", text), joints, warnings);
  }
  // Expects an InputError at line (and column when > 0) naming `fragment`.
  void ExpectError(const std::string& text, int line, int column, const std::string& fragment,
                   int joints = 2) {
    try {
      Load(text, joints);
      ADD_FAILURE() << "accepted:\n" << text;
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), dir_.File("p.csv"));
      EXPECT_EQ(e.line(), line) << e.what();
      if (column > 0) {
        EXPECT_EQ(e.column(), column) << e.what();
      }
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  }
  testing::TempDir dir_;
};

TEST_F(PoseCsv, ReadsReferencePointsSeatsCommentsAndWeights) {
  std::vector<std::string> warnings;
  const Observations data = Load(
      "# a comment\n\nid,q1,q2,x,y,z,seat,sigma\n"
      "a,90,-45,1,2,3,,0.5\n"
      "  # indented comment\n"
      "b,0,10,,,,A,0.01\n",
      2, &warnings);
  ASSERT_EQ(data.points.size(), 1u);
  ASSERT_EQ(data.seat_touches.size(), 1u);
  EXPECT_EQ(data.points[0].id, "a");
  EXPECT_EQ(data.points[0].source.line, 4);
  EXPECT_DOUBLE_EQ(data.points[0].joints_rad[0], DegToRad(90));
  EXPECT_DOUBLE_EQ(data.points[0].position_mm[2], 3);
  EXPECT_TRUE(data.points[0].has_sigma);
  EXPECT_DOUBLE_EQ(data.points[0].sigma_mm[1], 0.5);
  EXPECT_EQ(data.seat_touches[0].seat, "A");
  EXPECT_EQ(data.seat_touches[0].source.line, 6);
  EXPECT_TRUE(warnings.empty());
}

// armcal_plan --existing reads a plan.csv not yet measured: without x,y,z
// columns, a row with a seat is a seat touch and any other a reference
// point still to be measured; a pose file (LoadPoses) must have x,y,z for it.
TEST_F(PoseCsv, ExistingPlanOfSeatTouchesAndPoints) {
  const std::string plan = "id,q1,q2,seat\np1,10,20,A\np2,30,40,\np3,50,60,B\n";
  const Observations data = io::ParseExistingPoses(plan, "plan.csv", 2);
  ASSERT_EQ(data.seat_touches.size(), 2u);
  ASSERT_EQ(data.points.size(), 1u);
  EXPECT_EQ(data.seat_touches[1].seat, "B");
  EXPECT_EQ(data.seat_touches[1].id, "p3");
  EXPECT_DOUBLE_EQ(data.seat_touches[1].joints_rad[1], DegToRad(60));
  EXPECT_EQ(data.points[0].id, "p2");
  EXPECT_TRUE(data.points[0].position_mm.array().isNaN().all());
  ExpectError(plan, 3, 0, "expected x,y,z or a seat name, found neither");
}

TEST_F(PoseCsv, PerAxisSigmaBomCrlfQuotesTrailingComma) {
  const Observations data =
      Load("\xEF\xBB\xBFq1,q2,x,y,z,sx,sy,sz,\r\n\"1\",2,3,4,5,0.1,0.2,0.3,\r\n");
  ASSERT_EQ(data.points.size(), 1u);
  EXPECT_DOUBLE_EQ(data.points[0].sigma_mm[2], 0.3);
  EXPECT_DOUBLE_EQ(data.points[0].joints_rad[0], DegToRad(1));
}

// A row split by decimal commas is asked about; one with decimal points,
// whose extra field is another matter, is not.
TEST_F(PoseCsv, DecimalCommasAreAskedAbout) {
  const std::string hint = "(decimal commas? Numbers take a point: 12.5, not 12,5)";
  ExpectError("q1,q2,x,y,z\n10,25,30,40,12,5\n", 2, 16,
              "expected 5 fields as in the header, found 6 " + hint);
  try {
    Load("q1,q2,x,y,z\n1.5,2.5,3.5,4,5,6\n");
    ADD_FAILURE() << "accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()).find("decimal commas"), std::string::npos) << e.what();
  }
}

TEST_F(PoseCsv, UnknownColumnWarnsAndIsIgnored) {
  std::vector<std::string> warnings;
  const Observations data = Load("q1,q2,x,y,z,temp\n1,2,3,4,5,hot\n", 2, &warnings);
  EXPECT_EQ(data.points.size(), 1u);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("p.csv:1: unknown column temp (ignored)"), std::string::npos)
      << warnings[0];
}

// Thousands of extra columns: twenty named, the rest counted.
TEST_F(PoseCsv, ManyUnknownColumnsNameTwentyAndCountTheRest) {
  std::string header = "q1,q2,x,y,z", row = "1,2,3,4,5";
  for (int k = 1; k <= 5000; ++k) {
    header += ",u" + std::to_string(k);
    row += ",0";
  }
  std::vector<std::string> warnings;
  const Observations data = Load(header + "\n" + row + "\n", 2, &warnings);
  EXPECT_EQ(data.points.size(), 1u);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("p.csv:1: unknown columns u1, u2, "), std::string::npos);
  EXPECT_NE(warnings[0].find(", u20 and 4980 more (ignored)"), std::string::npos) << warnings[0];
  EXPECT_EQ(warnings[0].find("u21"), std::string::npos);
}

// A file pasted twice: every row of the copy repeats one of the first half,
// and is kept (a copy is the user's to remove); one warning names the first
// three. Rows that differ in any value but the id (a σ, a seat, a digit) are
// not copies.
TEST_F(PoseCsv, RowsRepeatingAnEarlierRowWarnOnce) {
  std::string rows;
  for (int k = 0; k < 40; ++k) {
    rows += "p" + std::to_string(k) + "," + std::to_string(k) + ",2," + std::to_string(3 * k) +
            ",4,5,0.01\n";
  }
  std::vector<std::string> warnings;
  Observations data = Load("id,q1,q2,x,y,z,sigma\n" + rows + rows, 2, &warnings);
  EXPECT_EQ(data.points.size(), 80u);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_EQ(warnings[0], dir_.File("p.csv") +
                             ": 40 rows repeat an earlier row in every value but the id (line 42 "
                             "repeats line 2, line 43 repeats line 3, line 44 repeats line 4, …): "
                             "each counts as another measurement of its pose; remove copies");
  warnings.clear();
  data = Load(
      "q1,q2,x,y,z,sigma,seat\n1,2,3,4,5,0.01,\n1,2,3,4,5,0.02,\n1,2,,,,0.01,A\n"
      "1,2,,,,0.01,B\n1,2,3,4,5.000001,0.01,\n",
      2, &warnings);
  EXPECT_EQ(data.num_poses(), 5u);
  EXPECT_TRUE(warnings.empty()) << warnings[0];
  // A copy found past a row that differs only in its σ.
  Load("q1,q2,x,y,z,sigma\n1,2,3,4,5,0.01\n1,2,3,4,5,0.02\n1,2,3,4,5,0.01\n", 2, &warnings);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("(line 4 repeats line 2)"), std::string::npos) << warnings[0];
}

// The rows of one file that are measurements of another: the same joint
// readings and position, whatever their σ or id; {line, line in the other}.
TEST_F(PoseCsv, SharedPointsAreTheSameMeasurement) {
  const Observations ident =
      Load("id,q1,q2,x,y,z\na,1,2,3,4,5\nb,6,7,8,9,10\nc,1,2,3,4,6\n", 2, nullptr);
  const Observations validation = Load(
      "id,q1,q2,x,y,z,sigma\nv1,6,7,8,9,10,0.02\nv2,1,2,3,4,5.000001,0.01\nv3,1,2,3,4,6,0.01\n"
      "v4,1,2.000001,3,4,5,0.01\n",
      2, nullptr);
  const std::vector<std::pair<int, int>> shared =
      io::FindSharedPoints(ident.points, validation.points);
  ASSERT_EQ(shared.size(), 2u);
  EXPECT_EQ(shared[0], std::make_pair(2, 3));
  EXPECT_EQ(shared[1], std::make_pair(4, 4));
  EXPECT_TRUE(io::FindSharedPoints(ident.points, {}).empty());
  EXPECT_TRUE(io::FindSharedPoints({}, validation.points).empty());
}

TEST_F(PoseCsv, EmptyFile) { ExpectError("", 1, 0, "empty file"); }
TEST_F(PoseCsv, OnlyComments) { ExpectError("# nothing\n\n", 1, 0, "empty file"); }
TEST_F(PoseCsv, NoHeader) { ExpectError("1,2,3,4,5\n", 1, 1, "expected a header line"); }
TEST_F(PoseCsv, HeaderOnly) { ExpectError("q1,q2,x,y,z\n", 1, 0, "no data rows"); }
TEST_F(PoseCsv, DuplicateColumn) {
  ExpectError("q1,q2,x,y,z,q2\n", 1, 13, "duplicate column \"q2\" (also column 2)");
}
TEST_F(PoseCsv, MissingJointColumn) {
  ExpectError("q1,q3,x,y,z\n1,2,3,4,5\n", 1, 0, "missing column q2", 3);
}
TEST_F(PoseCsv, JointCountDiffersFromModel) {
  ExpectError("q1,q2,q3,x,y,z\n1,2,3,4,5,6\n", 1, 7, "joint columns q1..q3 but the model has 2");
}
TEST_F(PoseCsv, MissingCoordinate) { ExpectError("q1,q2,x,y\n", 1, 0, "missing column z"); }
TEST_F(PoseCsv, NeitherPositionsNorSeats) {
  ExpectError("q1,q2,id\n1,2,a\n", 1, 0, "found neither");
}
TEST_F(PoseCsv, TooManyFields) {
  ExpectError("q1,q2,x,y,z\n1,2,3,4,5\n1,2,3,4,5,6\n", 3, 11,
              "expected 5 fields as in the header, found 6");
}
TEST_F(PoseCsv, TooFewFields) {
  ExpectError("q1,q2,x,y,z\n1,2,3,4\n", 2, 0, "expected 5 fields as in the header, found 4");
}
TEST_F(PoseCsv, NotANumber) {
  ExpectError("q1,q2,x,y,z\n1,abc,3,4,5\n", 2, 3,
              "column q2: expected a finite number, got \"abc\"");
}
TEST_F(PoseCsv, PartialNumber) {
  ExpectError("q1,q2,x,y,z\n1,2,3mm,4,5\n", 2, 5,
              "column x: expected a finite number, got \"3mm\"");
}
TEST_F(PoseCsv, NaN) { ExpectError("q1,q2,x,y,z\n1,2,3,nan,5\n", 2, 7, "column y"); }
TEST_F(PoseCsv, Inf) { ExpectError("q1,q2,x,y,z\n1,2,3,4,-inf\n", 2, 9, "column z"); }
TEST_F(PoseCsv, Overflow) { ExpectError("q1,q2,x,y,z\n1e999,2,3,4,5\n", 2, 1, "column q1"); }
TEST_F(PoseCsv, EmptyCoordinateOfThree) {
  ExpectError("q1,q2,x,y,z\n1,2,3,,5\n", 2, 7, "column y: expected a number, got an empty field");
}
TEST_F(PoseCsv, NonPositiveSigma) {
  ExpectError("q1,q2,x,y,z,sigma\n1,2,3,4,5,0\n", 2, 11, "standard deviation > 0");
}
TEST_F(PoseCsv, UnterminatedQuote) {
  ExpectError("q1,q2,x,y,z\n1,\"2,3,4,5\n", 2, 3, "unterminated quoted field");
}
TEST_F(PoseCsv, NotUtf8) { ExpectError("q1,q2,x,y,z\n1,2,3,4,\xff\n", 2, 9, "not UTF-8"); }
TEST(Utf8, ReplaceInvalidUtf8ReplacesEachBadByteAndKeepsTheRest) {
  EXPECT_EQ(io::ReplaceInvalidUtf8("plain \xc3\xa9"), "plain \xc3\xa9");
  EXPECT_EQ(io::ReplaceInvalidUtf8("a\xff"
                                   "b\xfe"),
            "a\xef\xbf\xbd"
            "b\xef\xbf\xbd");
  // A truncated sequence, an overlong form and a surrogate.
  EXPECT_EQ(io::ReplaceInvalidUtf8("\xe2\x84"), "\xef\xbf\xbd\xef\xbf\xbd");
  EXPECT_EQ(io::ReplaceInvalidUtf8("\xc0\xafx"), "\xef\xbf\xbd\xef\xbf\xbdx");
  EXPECT_EQ(io::FindInvalidUtf8(io::ReplaceInvalidUtf8("\xed\xa0\x80z")), 0u);
  EXPECT_EQ(io::ReplaceInvalidUtf8(""), "");
}

TEST_F(PoseCsv, BothPointAndSeat) {
  ExpectError("q1,q2,x,y,z,seat\n1,2,3,4,5,A\n", 2, 11, "not both");
}
TEST_F(PoseCsv, MissingFile) {
  EXPECT_THROW(io::LoadPoses(dir_.File("absent.csv"), 2), InputError);
}
TEST_F(PoseCsv, DirectoryIsNotAFile) {
  try {
    io::LoadPoses(dir_.path(), 2);
    ADD_FAILURE() << "a directory was read";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), dir_.path() + ": is a directory, expected a CSV file");
  }
}

}  // namespace
}  // namespace armcal

namespace armcal {
namespace {

// The reader's buffer starts small and grows: lines longer than the first
// block read whole, many lines across block boundaries keep their numbers,
// and a line beyond the limit is an error naming it.
TEST(CsvReader, LongLinesAcrossTheGrowingBuffer) {
  testing::TempDir dir;
  std::string text = "a,b\n";
  const std::string wide(200 << 10, 'x');  // 200 KiB: beyond the first 64 KiB block
  text += "1," + wide + "\n";
  for (int k = 0; k < 20000; ++k) text += std::to_string(k) + ",y\n";
  text += "last," + wide;  // no final newline
  const std::string path = dir.Write("long.csv", text);
  io::CsvReader reader(path);
  io::CsvRecord record;
  ASSERT_TRUE(reader.Next(&record));
  ASSERT_TRUE(reader.Next(&record));
  EXPECT_EQ(record.line, 2);
  EXPECT_EQ(record.fields[1].size(), wide.size());
  for (int k = 0; k < 20000; ++k) {
    ASSERT_TRUE(reader.Next(&record));
    ASSERT_EQ(record.fields[0], std::to_string(k));
    ASSERT_EQ(record.line, k + 3);
  }
  ASSERT_TRUE(reader.Next(&record));
  EXPECT_EQ(record.fields[0], "last");
  EXPECT_EQ(record.fields[1].size(), wide.size());
  EXPECT_FALSE(reader.Next(&record));

  const std::string too_long = dir.Write("too_long.csv", "a\n" + std::string(3 << 20, 'z') + "\n");
  io::CsvReader limited(too_long);
  ASSERT_TRUE(limited.Next(&record));
  try {
    limited.Next(&record);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(":2:"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("longer than the limit"), std::string::npos) << e.what();
  }
}

// What the writers put in a field, SplitCsvLine reads back (line breaks,
// which no field may span, become spaces).
TEST(CsvField, ReadsBackThroughSplitCsvLine) {
  const std::vector<std::string> texts = {"p1",      "-108.066838", "A,B",  "cone \"C\"", " lead",
                                          "trail\t", "in side",     "a\nb", "",           ","};
  std::string line;
  for (const std::string& text : texts) line += (line.empty() ? "" : ",") + io::CsvField(text);
  EXPECT_EQ(io::CsvField("p1"), "p1");
  EXPECT_EQ(io::CsvField("A,B"), "\"A,B\"");
  EXPECT_EQ(io::CsvField("in side"), "in side");
  io::CsvRecord record;
  io::SplitCsvLine(line, "t.csv", 1, &record);
  ASSERT_EQ(record.fields.size(), texts.size()) << line;
  for (size_t k = 0; k < texts.size(); ++k) {
    EXPECT_EQ(record.fields[k], k == 7 ? "a b" : texts[k]) << k << ": " << line;
  }
}

}  // namespace
}  // namespace armcal
