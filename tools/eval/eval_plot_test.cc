#include "tools/eval/eval_plot.h"

#include <cmath>
#include <fstream>
#include <sstream>

#include "tests/testing/test_env.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

TEST(EvalPlotTest, WritesAPngAndRejectsAnEmptyPlot) {
  testing::TempDir tmp;
  PlotSeries s = CdfSeries("errors", {3.0, 1.0, 2.0, std::nan(""), 5.0}, PlotColor(0));
  ASSERT_EQ(s.x.size(), 4u);  // the NaN is dropped
  EXPECT_EQ(s.x.front(), 1.0);
  EXPECT_EQ(s.y.back(), 1.0);
  EXPECT_DOUBLE_EQ(s.y.front(), 0.25);
  PlotOptions o;
  o.title = "t";
  std::string error;
  const fs::path png = tmp.path() / "a.png";
  ASSERT_TRUE(WritePlotPng(png, o, {s}, &error)) << error;
  const std::string bytes = testing::ReadFile(png);
  ASSERT_GT(bytes.size(), 100u);
  EXPECT_EQ(bytes.substr(1, 3), "PNG");
  EXPECT_FALSE(fs::exists(tmp.path() / "a.png.tmp"));

  PlotSeries empty;
  empty.x = {std::nan("")};
  empty.y = {1.0};
  EXPECT_FALSE(WritePlotPng(tmp.path() / "b.png", o, {empty}, &error));
  EXPECT_NE(error.find("no finite point"), std::string::npos) << error;
  EXPECT_FALSE(fs::exists(tmp.path() / "b.png"));
  EXPECT_FALSE(WritePlotPng(tmp.path() / "no/such/dir/c.png", o, {s}, &error));
}

}  // namespace
}  // namespace emloc::eval
