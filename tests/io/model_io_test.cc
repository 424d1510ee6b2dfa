#include "armcal/io/model_io.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "../testing/temp_files.h"
#include "../testing/test_arms.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/input_error.h"
#include "armcal/io/text_table.h"
#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {
namespace {

using testing::SourcePath;

// The fuzzers' seed corpus, run here on every build: each file parses or
// is an InputError, and returns (yaml-cpp's LoadAll never did on
// loadall_never_returned.yaml, which the fuzzers found).
TEST(ModelIo, TheFuzzersSeedCorpusParsesOrIsAnInputError) {
  int files = 0;
  for (const char* reader : {"model", "artifacts"}) {
    for (const auto& entry : std::filesystem::directory_iterator(
             SourcePath(std::string("tests/fuzz/corpus/") + reader))) {
      std::ifstream in(entry.path());
      std::stringstream text;
      text << in.rdbuf();
      SCOPED_TRACE(entry.path().string());
      ++files;
      try {
        if (std::string(reader) == "model") {
          io::ParseModel(text.str(), "corpus.yaml");
        } else {
          const std::set<std::string> seats = {"A", "B", "C"};
          io::ParseArtifacts(text.str(), "corpus.yaml", &seats, nullptr);
        }
      } catch (const InputError&) {
      }
    }
  }
  EXPECT_GE(files, 6);
}

TEST(ModelIo, LoadsSeedTable1) {
  const ArmModel arm = io::LoadModel(SourcePath("config/gao2016_nominal.yaml"));
  ASSERT_EQ(arm.num_joints(), 6);
  EXPECT_EQ(arm.name, "gao2016-nominal");
  EXPECT_DOUBLE_EQ(arm.links[0].d, 376);
  EXPECT_DOUBLE_EQ(arm.links[2].d, 751);
  EXPECT_DOUBLE_EQ(arm.links[3].a, 62);
  EXPECT_DOUBLE_EQ(arm.links[5].alpha, DegToRad(90));
  EXPECT_DOUBLE_EQ(arm.probe.l, 98);
  ASSERT_EQ(arm.joint_limits.size(), 6u);
  EXPECT_DOUBLE_EQ(arm.joint_limits[1].max, DegToRad(120));
  const ArmModel t3 = io::LoadModel(SourcePath("config/gao2016_table3.yaml"));
  EXPECT_DOUBLE_EQ(t3.probe.l, 97.866);
  EXPECT_DOUBLE_EQ(t3.links[3].d, -0.795);
}

TEST(ModelIo, RoundTripIsExactToPrintedPrecision) {
  sim::Rng rng(3);
  for (int n : {1, 6, 7, 12}) {
    ArmModel arm = testing::RandomArm(n, &rng);
    arm.name = "round \"trip\" " + std::to_string(n);
    arm.fixed = {"l", "theta1"};
    for (int j = 0; j < n; ++j) arm.joint_limits.push_back({-1.0 - j * 0.1, 2.0});
    const std::string text = io::ModelToYaml(arm, "a comment");
    const ArmModel back = io::ParseModel(text, "memory");
    ASSERT_EQ(back.num_joints(), n);
    EXPECT_EQ(back.name, arm.name);
    EXPECT_EQ(back.fixed, arm.fixed);
    for (const ParameterId& id : KinematicParameters(n, true)) {
      const double tolerance = IsAngle(id.kind) ? DegToRad(1e-9) : 1e-9;
      EXPECT_NEAR(GetParameter(back, id), GetParameter(arm, id), tolerance) << ParameterName(id);
    }
    for (int j = 0; j < n; ++j) {
      EXPECT_NEAR(back.joint_limits[j].min, arm.joint_limits[j].min, DegToRad(1e-9));
    }
    // Saving the loaded model again gives the same text.
    EXPECT_EQ(io::ModelToYaml(back, "a comment"), text);
  }
}

// Both conventions, with and without beta: the convention, which links carry
// beta, and every value read back; an mdh model is written as mdh.
TEST(ModelIo, ConventionsAndBetaRoundTrip) {
  sim::Rng rng(4);
  for (int form = 0; form < 4; ++form) {
    const DhConvention convention = form / 2 ? DhConvention::kModified : DhConvention::kStandard;
    for (int n : {1, 6, 12}) {
      const ArmModel arm = testing::RandomArmWithForm(n, &rng, convention, form % 2 == 1);
      const std::string text = io::ModelToYaml(arm, "");
      EXPECT_NE(text.find(std::string("convention: ") + DhConventionName(convention) + "\n"),
                std::string::npos);
      const ArmModel back = io::ParseModel(text, "memory");
      EXPECT_EQ(back.convention, convention);
      for (int j = 0; j < n; ++j) EXPECT_EQ(back.links[j].has_beta, arm.links[j].has_beta);
      for (const ParameterId& id : KinematicParameters(arm, true)) {
        const double tolerance = IsAngle(id.kind) ? DegToRad(1e-9) : 1e-9;
        EXPECT_NEAR(GetParameter(back, id), GetParameter(arm, id), tolerance) << ParameterName(id);
      }
      EXPECT_EQ(io::ModelToYaml(back, ""), text);
    }
  }
}

// The shipped industrial arm in dh with beta and in mdh: the same probe
// points, and the same points as the test's own dh-to-mdh conversion.
TEST(ModelIo, IndustrialArmInDhAndMdhPredictsTheSamePoints) {
  const ArmModel dh = io::LoadModel(SourcePath("config/industrial6_nominal.yaml"));
  const ArmModel mdh = io::LoadModel(SourcePath("config/industrial6_nominal_mdh.yaml"));
  EXPECT_EQ(dh.convention, DhConvention::kStandard);
  EXPECT_EQ(mdh.convention, DhConvention::kModified);
  EXPECT_TRUE(ParseParameterName("beta2", dh));
  EXPECT_TRUE(ParseParameterName("beta3", mdh));
  ArmModel tilted = dh;
  tilted.links[1].beta = DegToRad(0.05);  // the conversion with a beta that is not zero
  const ArmModel tilted_mdh = testing::ToModifiedDh(tilted);
  sim::Rng rng(5);
  for (int trial = 0; trial < 500; ++trial) {
    double q[6];
    for (int j = 0; j < 6; ++j) q[j] = rng.Uniform(dh.LimitOf(j).min, dh.LimitOf(j).max);
    EXPECT_LT((ProbePosition(dh, q) - ProbePosition(mdh, q)).norm(), 1e-9) << trial;
    EXPECT_LT((ProbePosition(tilted, q) - ProbePosition(tilted_mdh, q)).norm(), 1e-9) << trial;
  }
}

// A prior reads back as written, in internal units, with its entries'
// places in the file.
TEST(ModelIo, PriorRoundTrips) {
  ArmModel arm = io::LoadModel(SourcePath("config/gao2016_nominal.yaml"));
  ParameterPrior prior;
  prior.length_mm = 0.5;
  prior.angle_rad = DegToRad(0.1);
  prior.parameters = {
      {"d3", 0.2}, {"theta1", DegToRad(1.0)}, {"seat_A-1_x", 2.0}, {"base_rz", DegToRad(0.5)}};
  arm.prior = prior;
  const std::string text = io::ModelToYaml(arm, "");
  EXPECT_NE(text.find("prior:"), std::string::npos);
  const ArmModel back = io::ParseModel(text, "m.yaml");
  ASSERT_TRUE(back.prior.has_value());
  EXPECT_NEAR(*back.prior->length_mm, 0.5, 1e-12);
  EXPECT_NEAR(*back.prior->angle_rad, DegToRad(0.1), 1e-12);
  ASSERT_EQ(back.prior->parameters.size(), 4u);
  for (size_t k = 0; k < 4; ++k) {
    EXPECT_EQ(back.prior->parameters[k].name, prior.parameters[k].name);
    EXPECT_NEAR(back.prior->parameters[k].sigma, prior.parameters[k].sigma, 1e-12);
    EXPECT_GT(back.prior->parameters[k].line, 0);
  }
  EXPECT_EQ(back.prior->source, "m.yaml");
  EXPECT_EQ(io::ModelToYaml(back, ""), text);
  // Without a prior, none is written.
  arm.prior.reset();
  EXPECT_EQ(io::ModelToYaml(arm, "").find("prior:"), std::string::npos);
  // A prior with nothing in it (its keys unknown, warned) saves as one that
  // loads back; "prior:" alone did not (found by the model fuzzer).
  std::vector<std::string> warnings;
  const ArmModel empty =
      io::ParseModel("links:\n  - {theta: 0, d: 1, a: 2, alpha: 3}\nprobe: {l: 9}\nprior: {l: 0}\n",
                     "e.yaml", &warnings);
  ASSERT_TRUE(empty.prior.has_value());
  EXPECT_EQ(warnings.size(), 1u);
  const std::string saved = io::ModelToYaml(empty, "");
  const ArmModel reloaded = io::ParseModel(saved, "saved.yaml");
  ASSERT_TRUE(reloaded.prior.has_value());
  EXPECT_EQ(io::ModelToYaml(reloaded, ""), saved);
}

void ExpectModelError(const std::string& yaml, int line, const std::string& fragment) {
  try {
    io::ParseModel(yaml, "m.yaml");
    ADD_FAILURE() << "accepted: " << yaml;
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), line) << e.what();
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).rfind("m.yaml", 0), 0u) << e.what();
  }
}

const char kGood[] = "name: t\nlinks:\n  - {theta: 0, d: 1, a: 2, alpha: 3}\nprobe: {l: 9}\n";

TEST(ModelIo, RejectsBadModels) {
  ExpectModelError("", 0, "empty file");
  ExpectModelError("links: [\n", 2, "not valid YAML");
  // yaml-cpp stops at 500 levels and calls it "bad file".
  ExpectModelError("name: t\nlinks: " + std::string(600, '[') + std::string(600, ']') + "\n", 2,
                   "YAML nested too deeply");
  ExpectModelError("name: t\nprobe: {l: 9}\n", 1, "missing key \"links\"");
  ExpectModelError("name: t\nlinks:\n  - {theta: 0, d: 1, a: 2, alpha: 3}\n", 1,
                   "missing key \"probe\"");
  ExpectModelError("links:\n  - {theta: 0, d: 1, a: 2}\nprobe: {l: 9}\n", 2,
                   "links[1]: missing key \"alpha\"");
  ExpectModelError("links:\n  - {theta: 0, d: x1, a: 2, alpha: 3}\nprobe: {l: 9}\n", 2,
                   "links[1].d: expected a finite number, got \"x1\"");
  ExpectModelError("links:\n  - {theta: 0, d: .nan, a: 2, alpha: 3}\nprobe: {l: 9}\n", 2,
                   "links[1].d");
  ExpectModelError("links:\n  - {theta: 0, d: [1], a: 2, alpha: 3}\nprobe: {l: 9}\n", 2,
                   "expected a number, got a list");
  ExpectModelError("links: []\nprobe: {l: 9}\n", 1, "expected 1 to 12 links, got 0");
  std::string many = "links:\n";
  for (int i = 0; i < 13; ++i) many += "  - {theta: 0, d: 1, a: 2, alpha: 3}\n";
  ExpectModelError(many + "probe: {l: 9}\n", 2, "got 13");
  ExpectModelError(std::string(kGood) + "fixed: [theta1, bogus]\n", 5,
                   "fixed: unknown parameter \"bogus\"");
  ExpectModelError(std::string(kGood) + "fixed: [l, l]\n", 5, "listed twice");
  ExpectModelError(std::string(kGood) + "convention: MDH\n", 5, "expected dh (standard");
  ExpectModelError(std::string(kGood) + "joint_limits_deg: [[0, 1], [0, 1]]\n", 5,
                   "one [min, max] per joint");
  ExpectModelError(std::string(kGood) + "joint_limits_deg: [[5, 1]]\n", 5, "min must be below max");
  ExpectModelError("links:\n  - {theta: 0, d: 1, a: 2, alpha: 3, d: 4}\nprobe: {l: 9}\n", 2,
                   "duplicate key \"d\"");
}

void ExpectModelErrorAt(const std::string& yaml, int line, int column,
                        const std::string& fragment) {
  try {
    io::ParseModel(yaml, "m.yaml");
    ADD_FAILURE() << "accepted: " << yaml;
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), line) << e.what();
    EXPECT_EQ(e.column(), column) << e.what();
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    for (const char c : std::string(e.what())) {
      EXPECT_GE(static_cast<unsigned char>(c), 0x20) << "a control byte in " << e.what();
    }
    EXPECT_EQ(io::FindInvalidUtf8(e.what()), 0u) << e.what();
  }
}

TEST(ModelIo, BytesThatAreNotUtf8AreAnErrorAtTheirLineAndColumn) {
  ExpectModelErrorAt("name: \"t\xff\"\nlinks: []\n", 1, 9, "not UTF-8");
  ExpectModelErrorAt("name: t\nlinks:\n  - {theta: 0, d: 1, \xc3(a: 2, alpha: 3}\n", 3, 22,
                     "not UTF-8");
  // A UTF-16 file (its byte-order mark is not UTF-8).
  ExpectModelErrorAt(std::string("\xff\xfen\0a\0", 6), 1, 1, "not UTF-8");
  // yaml-cpp's own message quotes the character it refuses: escaped here.
  ExpectModelErrorAt("name: \"a\\\x01\"\n", 1, 11, "unknown escape character: \\x01");
  // Escapes that are not Unicode scalar values are refused by yaml-cpp.
  ExpectModelErrorAt("name: \"t\\ud800\"\n", 1, 15, "not valid YAML");
}

TEST(ModelIo, WrittenModelsLoadAgainWhateverTheNameAndCommentHold) {
  ArmModel arm = io::ParseModel(kGood, "m.yaml");
  const std::string path_bytes = "/data/p\xff\r\nq.csv";  // a Linux path may hold any byte
  for (const std::string& name :
       {std::string("quote \" backslash \\ tab\t"), std::string("new\nline\rcr\x01\x7f"),
        std::string("\0nul", 4), std::string("Messarm \xc3\xa9 \xe2\x84\x96 \xf0\x9f\x93\x90")}) {
    arm.name = name;
    const std::string text = io::ModelToYaml(arm, "from " + path_bytes + "\nsecond line");
    EXPECT_EQ(io::FindInvalidUtf8(text), 0u) << text;
    const ArmModel back = io::ParseModel(text, "written.yaml");
    EXPECT_EQ(back.name, name) << text;
    EXPECT_EQ(text.rfind("# from /data/p\xef\xbf\xbd\n# \n# q.csv\n# second line\nname: ", 0), 0u)
        << text;
  }
  // A name that is not UTF-8 (set by a program, not read) is written as U+FFFD.
  arm.name = "bad\xfe";
  EXPECT_EQ(io::ParseModel(io::ModelToYaml(arm, ""), "written.yaml").name, "bad\xef\xbf\xbd");
}

TEST(ModelIo, UnknownKeysWarn) {
  std::vector<std::string> warnings;
  io::ParseModel(std::string(kGood) + "colour: red\n", "m.yaml", &warnings);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("m.yaml:5:1: model: unknown key \"colour\""), std::string::npos)
      << warnings[0];
}

TEST(ModelIo, MissingFileIsAnInputError) {
  EXPECT_THROW(io::LoadModel("/nonexistent/arm.yaml"), InputError);
}

// What a wrong path can name instead of a model: each is a one-line error.
TEST(ModelIo, DirectoriesAndEndlessDevicesAreNotModels) {
  testing::TempDir dir;
  auto message = [](const std::string& path) {
    try {
      io::LoadModel(path);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_EQ(message(dir.path()), dir.path() + ": is a directory, expected the model file");
  EXPECT_EQ(message("/dev/zero"), "/dev/zero: larger than 64 MiB: not a model file");
  EXPECT_EQ(message("/nonexistent/arm.yaml"),
            "/nonexistent/arm.yaml: cannot open the model file for reading: No such file or "
            "directory");
}

}  // namespace
}  // namespace armcal
