// report.html in a real browser: headless Chromium renders the page made by
// armcal_calibrate; the dumped DOM must hold every section and plot with
// real SVG geometry, and the screenshot must not be blank.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <set>

#include "../testing/png.h"
#include "../testing/temp_files.h"
#include "../testing/test_arms.h"

namespace armcal {
namespace {

using testing::CountOccurrences;
using testing::ReadFile;

std::string Chromium() {
  for (const char* candidate :
       {"/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome"}) {
    if (std::filesystem::exists(candidate)) return candidate;
  }
  return "";
}

int Shell(const std::string& command) {
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

class BrowserReport : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir;
    const std::string cmd =
        std::string(ARMCAL_BINARY_DIR) +
        "/armcal_calibrate --model=" + testing::SourcePath("config/gao2016_nominal.yaml") +
        " --poses=" + testing::SourcePath("datasets/gao2016_sim/ident_50.csv") +
        " --validation=" + testing::SourcePath("datasets/gao2016_sim/valid_200.csv") +
        " --out_dir=" + dir_->File("out") + " --quiet > /dev/null";
    ASSERT_EQ(Shell(cmd), 0);
    chromium_ = Chromium();
    if (chromium_.empty()) return;
    const std::string flags =
        " --headless --no-sandbox --disable-gpu --disable-quic --no-first-run"
        " --disable-background-networking --disable-component-update --disable-sync"
        " --user-data-dir=" +
        dir_->File("profile") + " ";
    const std::string url = "file://" + dir_->File("out/report.html");
    Shell("timeout 120 " + chromium_ + flags + "--dump-dom " + url + " > " +
          dir_->File("dom.html") + " 2>/dev/null");
    Shell("timeout 120 " + chromium_ + flags + "--window-size=1200,3000 --screenshot=" +
          dir_->File("shot.png") + " " + url + " > /dev/null 2>&1");
    dom_ = new std::string(ReadFile(dir_->File("dom.html")));
  }
  static void TearDownTestSuite() {
    delete dir_;
    delete dom_;
  }
  void SetUp() override {
    if (chromium_.empty()) {
      if (std::getenv("ARMCAL_ALLOW_NO_BROWSER")) GTEST_SKIP() << "no Chromium";
      FAIL() << "Chromium is not installed (scripts/test.sh installs the chromium package; "
                "set ARMCAL_ALLOW_NO_BROWSER=1 to skip)";
    }
  }
  // The markup of the element with this id, up to its closing tag.
  static std::string Element(const std::string& id, const std::string& tag) {
    const size_t start = dom_->find("id=\"" + id + "\"");
    if (start == std::string::npos) return "";
    const size_t end = dom_->find("</" + tag + ">", start);
    return dom_->substr(start, end == std::string::npos ? std::string::npos : end - start);
  }
  static testing::TempDir* dir_;
  static std::string chromium_;
  static std::string* dom_;
};
testing::TempDir* BrowserReport::dir_ = nullptr;
std::string BrowserReport::chromium_;
std::string* BrowserReport::dom_ = nullptr;

// The value of the first name="…" at or after `from` in `text` ("" if none).
std::string AttributeAfter(const std::string& text, size_t from, const std::string& name) {
  const std::string key = name + "=\"";
  const size_t begin = text.find(key, from);
  if (begin == std::string::npos) return "";
  const size_t value = begin + key.size();
  const size_t end = text.find('"', value);
  return end == std::string::npos ? "" : text.substr(value, end - value);
}

TEST_F(BrowserReport, EverySectionIsInTheRenderedDom) {
  ASSERT_GT(dom_->size(), 10000u);
  for (const char* id :
       {"summary", "tables", "error-plots", "histogram", "parameters", "correlation", "spectrum",
        "couplings", "point-uncertainty", "outliers", "warnings"}) {
    EXPECT_FALSE(Element(id, "section").empty()) << id;
  }
  EXPECT_NE(Element("table-before", "table").find("1.6267"), std::string::npos);
  EXPECT_NE(Element("couplings", "section").find("mm/rad"), std::string::npos);
  // Nothing is fetched: no external URL, no script.
  EXPECT_EQ(ReadFile(dir_->File("out/report.html")).find("http"), std::string::npos);
  EXPECT_EQ(dom_->find("<script"), std::string::npos);
}

TEST_F(BrowserReport, EveryPlotHasGeometry) {
  for (const char* id : {"error-plot-x", "error-plot-y", "error-plot-z", "error-plot-after-x",
                         "point-uncertainty-plot"}) {
    const std::string svg = Element(id, "svg");
    ASSERT_FALSE(svg.empty()) << id;
    const std::string coords = AttributeAfter(svg, 0, "points");
    ASSERT_FALSE(coords.empty()) << id;
    EXPECT_GE(std::count(coords.begin(), coords.end(), ','), 50) << id;
    EXPECT_GE(std::count(svg.begin(), svg.end(), '<'), 100) << id;  // markers
  }
  for (const char* id : {"error-histogram", "singular-values"}) {
    const std::string svg = Element(id, "svg");
    ASSERT_FALSE(svg.empty()) << id;
    int tall = 0;
    for (size_t p = svg.find("class=\"bar\""); p != std::string::npos;
         p = svg.find("class=\"bar\"", p + 1)) {
      const std::string height = AttributeAfter(svg.substr(0, svg.find('>', p)), p, "height");
      tall += !height.empty() && std::stod(height) > 0.5;
    }
    EXPECT_GE(tall, 5) << id;
  }
  // Every one of the 25 singular values is a bar, the two zero ones (the
  // couplings) a short bar at the floor; the threshold is named where no bar hides it.
  const std::string spectrum = Element("singular-values", "svg");
  EXPECT_EQ(CountOccurrences(spectrum, "class=\"bar\""), 25u);
  for (size_t p = spectrum.find("class=\"bar\""); p != std::string::npos;
       p = spectrum.find("class=\"bar\"", p + 1)) {
    const std::string height =
        AttributeAfter(spectrum.substr(0, spectrum.find('>', p)), p, "height");
    ASSERT_FALSE(height.empty());
    EXPECT_GE(std::stod(height), 2.9);
  }
  EXPECT_NE(spectrum.find(">rank threshold<"), std::string::npos);
  const std::string heat = Element("correlation-heatmap", "svg");
  EXPECT_EQ(CountOccurrences(heat, "class=\"cell\""), 23u * 23u);
  EXPECT_NE(heat.find(">theta1<"), std::string::npos);
  const std::string table = Element("parameter-table", "table");
  EXPECT_EQ(CountOccurrences(table, "class=\"bar-chart\""), 25u);
}

TEST_F(BrowserReport, ScreenshotIsNotBlank) {
  testing::Image image;
  std::string why;
  ASSERT_TRUE(testing::DecodePng(ReadFile(dir_->File("shot.png")), &image, &why)) << why;
  EXPECT_EQ(image.width, 1200);
  size_t ink = 0;
  std::set<uint32_t> colours;
  for (size_t p = 0; p < image.rgb.size() / 3; ++p) {
    const uint8_t r = image.rgb[3 * p], g = image.rgb[3 * p + 1], b = image.rgb[3 * p + 2];
    ink += (r < 200 || g < 200 || b < 200);
    if (colours.size() < 1000) colours.insert((r << 16) | (g << 8) | b);
  }
  const double fraction = static_cast<double>(ink) / (image.rgb.size() / 3);
  EXPECT_GT(fraction, 0.01);
  EXPECT_GT(colours.size(), 20u);  // text, red and blue series, grid
}

}  // namespace
}  // namespace armcal
