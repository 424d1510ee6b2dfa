// Runs every row of docs/INPUTS.md against its reader.
#include <gtest/gtest.h>

#include <fstream>
#include <optional>
#include <sstream>

#include "../testing/test_arms.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"

namespace armcal {
namespace {

struct Row {
  std::string reader, rule, input, where, message;
};

std::string Unescape(const std::string& text) {
  std::string out;
  for (size_t i = 0; i < text.size(); ++i) {
    if (text[i] != '\\' || i + 1 == text.size()) {
      out += text[i];
      continue;
    }
    const char c = text[++i];
    if (c == 'n')
      out += '\n';
    else if (c == 'r')
      out += '\r';
    else if (c == 't')
      out += '\t';
    else if (c == 'x') {
      out += static_cast<char>(std::stoi(text.substr(i + 1, 2), nullptr, 16));
      i += 2;
    } else {
      out += c;
    }
  }
  const std::string long_marker = "{{LONG}}", links_marker = "{{13LINKS}}",
                    deep_marker = "{{DEEP}}", seats_marker = "{{201SEATS}}";
  if (size_t p = out.find(seats_marker); p != std::string::npos) {
    std::string rows;  // seats S1..S201, one touch each
    for (int i = 1; i <= 201; ++i) rows += "1,2,S" + std::to_string(i) + "\n";
    out.replace(p, seats_marker.size(), rows);
  }
  if (size_t p = out.find(deep_marker); p != std::string::npos) {
    out.replace(p, deep_marker.size(), std::string(600, '[') + std::string(600, ']'));
  }
  if (size_t p = out.find(long_marker); p != std::string::npos) {
    out.replace(p, long_marker.size(), std::string(1048600, '7'));
  }
  if (size_t p = out.find(links_marker); p != std::string::npos) {
    std::string links;
    for (int i = 0; i < 13; ++i) links += "  - {theta: 0, d: 1, a: 2, alpha: 3}\n";
    out.replace(p, links_marker.size(), links);
  }
  return out;
}

// A rule row: | reader | rule | `input` | where | `message` |, where the
// rule and where cells hold no '|' (the input and message may).
std::optional<Row> ParseRow(const std::string& line) {
  Row row;
  for (const char* reader : {"poses", "joints", "existing", "model", "artifacts", "seats"}) {
    if (line.rfind(std::string("| ") + reader + " | ", 0) == 0) row.reader = reader;
  }
  const std::string tail = "` |";
  if (row.reader.empty() || line.size() < tail.size() ||
      line.compare(line.size() - tail.size(), tail.size(), tail) != 0) {
    return std::nullopt;
  }
  const size_t rule_begin = row.reader.size() + 5;  // after "| reader | "
  const size_t rule_end = line.find(" | `", rule_begin);
  const size_t message_end = line.size() - tail.size();
  const size_t where_end = line.rfind(" | `", message_end);
  const size_t input_end =
      where_end == std::string::npos ? where_end : line.rfind("` | ", where_end);
  if (rule_end == std::string::npos || input_end == std::string::npos || input_end < rule_end + 4 ||
      where_end + 4 > message_end ||
      line.substr(rule_begin, rule_end - rule_begin).find('|') != std::string::npos ||
      line.substr(input_end + 4, where_end - input_end - 4).find('|') != std::string::npos) {
    return std::nullopt;
  }
  auto trimmed = [](std::string s) { return s.erase(s.find_last_not_of(' ') + 1); };
  row.rule = trimmed(line.substr(rule_begin, rule_end - rule_begin));
  row.input = Unescape(line.substr(rule_end + 4, input_end - rule_end - 4));
  row.where = trimmed(line.substr(input_end + 4, where_end - input_end - 4));
  if (row.rule.empty() || row.where.empty()) return std::nullopt;
  row.message = line.substr(where_end + 4, message_end - where_end - 4);
  return row;
}

std::vector<Row> ReadTable() {
  std::ifstream in(testing::SourcePath("docs/INPUTS.md"));
  std::vector<Row> rows;
  std::string line;
  while (std::getline(in, line)) {
    if (std::optional<Row> row = ParseRow(line)) rows.push_back(*row);
  }
  return rows;
}

TEST(Inputs, EveryDocumentedRuleHolds) {
  const std::vector<Row> rows = ReadTable();
  ASSERT_GE(rows.size(), 70u);
  const std::set<std::string> seats = {"A", "B", "C"};
  for (const Row& row : rows) {
    SCOPED_TRACE(row.reader + ": " + row.rule);
    std::vector<std::string> warnings;
    try {
      if (row.reader == "poses")
        io::ParsePoses(row.input, "p.csv", 2, &warnings);
      else if (row.reader == "joints")
        io::ParseJointReadings(row.input, "j.csv", 2, &warnings);
      else if (row.reader == "existing")
        io::ParseExistingPoses(row.input, "e.csv", 2, &warnings);
      else if (row.reader == "model")
        io::ParseModel(row.input, "m.yaml", &warnings);
      else if (row.reader == "seats")
        io::ParseSeatPositions(row.input, "s.yaml");
      else
        io::ParseArtifacts(row.input, "a.yaml", &seats, &warnings);
      if (row.where == "accepted") {
        EXPECT_TRUE(warnings.empty());
      } else if (row.where == "warning") {
        ASSERT_EQ(warnings.size(), 1u);
        EXPECT_NE(warnings[0].find(row.message), std::string::npos) << warnings[0];
      } else {
        ADD_FAILURE() << "accepted, expected " << row.message;
      }
    } catch (const InputError& e) {
      ASSERT_NE(row.where, "accepted") << e.what();
      ASSERT_NE(row.where, "warning") << e.what();
      const int line = std::stoi(row.where);
      const size_t colon = row.where.find(':');
      EXPECT_EQ(e.line(), line) << e.what();
      if (colon != std::string::npos) {
        EXPECT_EQ(e.column(), std::stoi(row.where.substr(colon + 1))) << e.what();
      }
      EXPECT_NE(e.message().find(row.message), std::string::npos) << e.what();
      const std::string prefix = row.reader == "poses"      ? "p.csv"
                                 : row.reader == "joints"   ? "j.csv"
                                 : row.reader == "existing" ? "e.csv"
                                 : row.reader == "model"    ? "m.yaml"
                                 : row.reader == "seats"    ? "s.yaml"
                                                            : "a.yaml";
      EXPECT_EQ(std::string(e.what()).rfind(prefix, 0), 0u) << e.what();
    }
  }
}

}  // namespace
}  // namespace armcal
