#include "emloc/runtime/parameters.h"

#include <cstdint>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tests/testing/test_env.h"

namespace emloc::runtime {
namespace {

Parameters Load(const std::string& yaml) {
  Parameters p;
  std::string error;
  EXPECT_TRUE(Parameters::FromYamlText(yaml, "launch_configs/demo.yaml", "replay", &p, &error))
      << error;
  return p;
}

void ExpectNames(const Status& s, const std::string& key) {
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("launch_configs/demo.yaml"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("component 'replay'"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("parameter '" + key + "'"), std::string::npos) << s.message();
}

TEST(ParametersTest, ReadsEveryType) {
  Parameters p = Load(
      "flag: true\n"
      "off: no\n"
      "n: -42\n"
      "rate: 2.5\n"
      "whole: 3\n"
      "name: corridor\n"
      "gains: [1, 2.5, -3e2]\n"
      "topics: [a, b]\n");
  bool flag = false, off = true;
  int64_t n = 0;
  int small = 0;
  double rate = 0, whole = 0;
  std::string name;
  std::vector<double> gains;
  std::vector<std::string> topics;
  EXPECT_TRUE(p.Get("flag", &flag));
  EXPECT_TRUE(p.Get("off", &off));
  EXPECT_TRUE(p.Get("n", &n));
  EXPECT_TRUE(p.Get("n", &small));
  EXPECT_TRUE(p.Get("rate", &rate));
  EXPECT_TRUE(p.Get("whole", &whole));  // an integer is a number
  EXPECT_TRUE(p.Get("name", &name));
  EXPECT_TRUE(p.Get("gains", &gains));
  EXPECT_TRUE(p.Get("topics", &topics));
  EXPECT_TRUE(flag);
  EXPECT_FALSE(off);
  EXPECT_EQ(n, -42);
  EXPECT_EQ(small, -42);
  EXPECT_DOUBLE_EQ(rate, 2.5);
  EXPECT_DOUBLE_EQ(whole, 3.0);
  EXPECT_EQ(name, "corridor");
  EXPECT_EQ(gains, (std::vector<double>{1.0, 2.5, -300.0}));
  EXPECT_EQ(topics, (std::vector<std::string>{"a", "b"}));
  EXPECT_TRUE(p.CheckAllUsed().ok());
  EXPECT_TRUE(p.status().ok());
}

TEST(ParametersTest, MissingOptionalKeyKeepsDefaultWithoutError) {
  Parameters p = Load("a: 1\n");
  double rate = 7.0;
  EXPECT_FALSE(p.Get("rate", &rate));
  EXPECT_DOUBLE_EQ(rate, 7.0);
  int64_t a = 0;
  EXPECT_TRUE(p.Get("a", &a));
  EXPECT_TRUE(p.status().ok());
}

TEST(ParametersTest, WrongTypeNamesFileComponentKeyAndValue) {
  Parameters p = Load("topic: x\nrate: fast\n");
  double rate = 1.0;
  EXPECT_FALSE(p.Get("rate", &rate));
  EXPECT_DOUBLE_EQ(rate, 1.0);
  ExpectNames(p.status(), "rate");
  EXPECT_NE(p.status().message().find("expected a number, got 'fast'"), std::string::npos)
      << p.status().message();
  EXPECT_NE(p.status().message().find("demo.yaml:2:"), std::string::npos) << "line number";
}

TEST(ParametersTest, RejectsNearMisses) {
  Parameters p = Load(
      "i: 1.5\n"
      "b: 1\n"
      "d: 1.0x\n"
      "nan: .nan\n"
      "seq: 3\n"
      "s: [a]\n"
      "bad_item: [1, x]\n"
      "nested: {a: 1}\n"
      "empty:\n"
      "big: 99999999999\n");
  int64_t i;
  bool b;
  double d, nan;
  std::vector<double> seq, bad_item;
  std::string s, nested, empty;
  int big;
  EXPECT_FALSE(p.Get("i", &i));
  EXPECT_FALSE(p.Get("b", &b));
  EXPECT_FALSE(p.Get("d", &d));
  EXPECT_FALSE(p.Get("nan", &nan));
  EXPECT_FALSE(p.Get("seq", &seq));
  EXPECT_FALSE(p.Get("s", &s));
  EXPECT_FALSE(p.Get("bad_item", &bad_item));
  EXPECT_FALSE(p.Get("nested", &nested));
  EXPECT_FALSE(p.Get("empty", &empty));
  EXPECT_FALSE(p.Get("big", &big));
  EXPECT_EQ(p.errors().size(), 10u);
  for (const auto& e : p.errors()) {
    EXPECT_NE(e.find("launch_configs/demo.yaml"), std::string::npos) << e;
    EXPECT_NE(e.find("component 'replay'"), std::string::npos) << e;
  }
  EXPECT_NE(p.status().message().find("(and 9 more)"), std::string::npos) << p.status().message();
}

TEST(ParametersTest, RequireReportsMissingKey) {
  Parameters p = Load("other: 1\n");
  std::string file;
  EXPECT_FALSE(p.Require("file", &file));
  ExpectNames(p.status(), "file");
  EXPECT_NE(p.status().message().find("missing"), std::string::npos);
}

TEST(ParametersTest, CheckAllUsedReportsUnknownKeysWithKnownOnes) {
  Parameters p = Load("rate: 2\nrtae: 3\n");
  double rate;
  std::string topic;
  p.Get("rate", &rate);
  p.Get("topic", &topic);  // absent, but a known key
  const Status s = p.CheckAllUsed();
  ExpectNames(s, "rtae");
  EXPECT_NE(s.message().find("unknown parameter"), std::string::npos);
  EXPECT_NE(s.message().find("rate"), std::string::npos);
  EXPECT_NE(s.message().find("topic"), std::string::npos);
  // Reported once.
  p.CheckAllUsed();
  EXPECT_EQ(p.errors().size(), 1u);
}

TEST(ParametersTest, NonMapBlockAndSyntaxErrorsNameFileAndComponent) {
  Parameters p;
  std::string error;
  EXPECT_FALSE(Parameters::FromYamlText("[1, 2]", "f.yaml", "cam", &p, &error));
  EXPECT_NE(error.find("f.yaml"), std::string::npos) << error;
  EXPECT_NE(error.find("'cam'"), std::string::npos) << error;
  EXPECT_FALSE(Parameters::FromYamlText("a: [1, 2\n", "f.yaml", "cam", &p, &error));
  EXPECT_NE(error.find("f.yaml:"), std::string::npos) << error;
  EXPECT_NE(error.find("syntax"), std::string::npos) << error;
}

TEST(ParametersTest, ScalarParsers) {
  int64_t i = 0;
  EXPECT_TRUE(ParseInt64("+17", &i));
  EXPECT_EQ(i, 17);
  EXPECT_FALSE(ParseInt64(" 1", &i));
  EXPECT_FALSE(ParseInt64("1 ", &i));
  EXPECT_FALSE(ParseInt64("99999999999999999999", &i));
  double d = 0;
  EXPECT_TRUE(ParseDouble("1e-3", &d));
  EXPECT_DOUBLE_EQ(d, 1e-3);
  EXPECT_TRUE(ParseDouble(".inf", &d));
  EXPECT_FALSE(ParseDouble("nan", &d));
  EXPECT_FALSE(ParseDouble("", &d));
  bool b = false;
  EXPECT_TRUE(ParseBool("yes", &b));
  EXPECT_TRUE(b);
  EXPECT_FALSE(ParseBool("1", &b));
}

}  // namespace
}  // namespace emloc::runtime
