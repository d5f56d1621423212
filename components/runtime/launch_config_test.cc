#include "emloc/runtime/launch_config.h"

#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "emloc/runtime/registry.h"
#include "tests/testing/test_env.h"

namespace emloc::runtime {
namespace {

constexpr const char* kFile = "launch_configs/demo.yaml";

class LaunchConfigTest : public ::testing::Test {
 protected:
  LaunchConfigTest() {
    auto factory = [](ComponentContext c) { return std::make_unique<Component>(std::move(c)); };
    registry_.Register("replay", factory);
    registry_.Register("localizer", factory);
  }

  Status Parse(const std::string& text, LaunchConfig* config = nullptr) {
    LaunchConfig local;
    return ParseLaunchConfigText(text, kFile, &registry_, config != nullptr ? config : &local);
  }

  // The error names the file, the component and the key.
  void ExpectError(const std::string& text, const std::string& component, const std::string& key) {
    const Status s = Parse(text);
    ASSERT_FALSE(s.ok()) << text;
    EXPECT_NE(s.message().find(kFile), std::string::npos) << s.message();
    if (!component.empty()) {
      EXPECT_NE(s.message().find("'" + component + "'"), std::string::npos) << s.message();
    }
    EXPECT_NE(s.message().find(key), std::string::npos) << s.message();
    EXPECT_EQ(s.message().find('\n'), std::string::npos) << "one line: " << s.message();
  }

  ComponentRegistry registry_;
};

constexpr const char* kValid = R"(# a comment
launch:
  domain_id: 7
  shutdown_timeout_s: 1.5
  log_level: warn
components:
  replay:
    type: replay
    device_id: phone1
    parameters:
      file: ../shared/data/ilc/trace1
      rate: 2.0
  localizer:
    type: localizer
    process: filter
  replay_b:
    type: replay
)";

TEST_F(LaunchConfigTest, SecurityKeysGoTogetherAndNeedADomain) {
  LaunchConfig config;
  ASSERT_TRUE(Parse("launch:\n  domain_id: 3\n  security_dir: sec\n  security_identity: robot1\ncomponents:\n  replay:\n    type: replay\n",
                    &config)
                  .ok());
  EXPECT_EQ(config.security_dir, "sec");
  EXPECT_EQ(config.security_identity, "robot1");
  ExpectError("launch:\n  domain_id: 3\n  security_dir: sec\ncomponents:\n  replay:\n    type: replay\n", "", "go together");
  ExpectError("launch:\n  security_dir: sec\n  security_identity: r\ncomponents:\n  replay:\n    type: replay\n", "", "domain_id");
  ExpectError("launch:\n  domain_id: 3\n  security_dir: [a]\n  security_identity: r\ncomponents:\n  replay:\n    type: replay\n", "",
              "security_dir");
}

TEST_F(LaunchConfigTest, ValidConfigParses) {
  LaunchConfig config;
  const Status s = Parse(kValid, &config);
  ASSERT_TRUE(s.ok()) << s.message();
  EXPECT_EQ(config.file, kFile);
  ASSERT_TRUE(config.domain_id.has_value());
  EXPECT_EQ(*config.domain_id, 7u);
  EXPECT_DOUBLE_EQ(config.shutdown_timeout_s, 1.5);
  EXPECT_EQ(config.log_level, "warn");
  ASSERT_EQ(config.components.size(), 3u);
  // File order is kept: it is the start order.
  EXPECT_EQ(config.components[0].name, "replay");
  EXPECT_EQ(config.components[1].name, "localizer");
  EXPECT_EQ(config.components[2].name, "replay_b");
  EXPECT_EQ(config.components[0].device_id, "phone1");
  EXPECT_EQ(config.components[0].process, "main");
  EXPECT_EQ(config.components[1].process, "filter");
  EXPECT_EQ(config.components[0].line, 7);
  EXPECT_EQ(config.ProcessNames(), (std::vector<std::string>{"main", "filter"}));
  EXPECT_EQ(config.ComponentsOf("main").size(), 2u);
  // Parameters are kept for the component, still naming file and component.
  Parameters params = config.components[0].parameters;
  double rate = 0;
  EXPECT_TRUE(params.Get("rate", &rate));
  EXPECT_DOUBLE_EQ(rate, 2.0);
  EXPECT_FALSE(params.Get("file", &rate));  // a path is not a number
  EXPECT_NE(params.status().message().find("component 'replay': parameter 'file'"),
            std::string::npos)
      << params.status().message();
  // A component without a parameters block still names itself.
  Parameters none = config.components[1].parameters;
  std::string x;
  none.Require("map", &x);
  EXPECT_NE(none.status().message().find(std::string(kFile) + ": component 'localizer'"),
            std::string::npos)
      << none.status().message();
}

TEST_F(LaunchConfigTest, DefaultsWithoutLaunchBlock) {
  LaunchConfig config;
  ASSERT_TRUE(Parse("components:\n  r:\n    type: replay\n", &config).ok());
  EXPECT_FALSE(config.domain_id.has_value());
  EXPECT_DOUBLE_EQ(config.shutdown_timeout_s, 2.0);
}

TEST_F(LaunchConfigTest, UnknownComponentType) {
  ExpectError("components:\n  cam:\n    type: camera\n", "cam", "key 'type'");
  const Status s = Parse("components:\n  cam:\n    type: camera\n");
  EXPECT_NE(s.message().find("'camera'"), std::string::npos);
  EXPECT_NE(s.message().find("localizer, replay"), std::string::npos) << "lists registered types";
  EXPECT_NE(s.message().find("demo.yaml:3:"), std::string::npos) << s.message();
}

TEST_F(LaunchConfigTest, UnknownComponentKey) {
  ExpectError("components:\n  r:\n    type: replay\n    paramters:\n      a: 1\n", "r",
              "key 'paramters'");
}

TEST_F(LaunchConfigTest, UnknownLaunchKey) {
  ExpectError("launch:\n  domain: 3\ncomponents:\n  r:\n    type: replay\n", "", "key 'domain'");
}

TEST_F(LaunchConfigTest, UnknownTopLevelKey) {
  ExpectError("component:\n  r:\n    type: replay\n", "", "key 'component'");
}

TEST_F(LaunchConfigTest, WrongTypes) {
  ExpectError("launch:\n  domain_id: zero\ncomponents:\n  r:\n    type: replay\n", "",
              "key 'domain_id'");
  ExpectError("launch:\n  shutdown_timeout_s: -1\ncomponents:\n  r:\n    type: replay\n", "",
              "key 'shutdown_timeout_s'");
  ExpectError("components:\n  r:\n    type: [replay]\n", "r", "key 'type'");
  ExpectError("components:\n  r:\n    type: replay\n    process: {a: 1}\n", "r", "key 'process'");
  ExpectError("components:\n  r:\n    type: replay\n    process: my-proc\n", "r", "key 'process'");
  ExpectError("components:\n  r:\n    type: replay\n    parameters: [1, 2]\n", "r", "'r'");
  ExpectError("components:\n  r: replay\n", "r", "'type:'");
  ExpectError("components: [a, b]\n", "", "key 'components'");
}

TEST_F(LaunchConfigTest, MissingValues) {
  ExpectError("components:\n  r:\n    device_id: phone\n", "r", "key 'type'");
  ExpectError("components:\n  r:\n    type:\n", "r", "key 'type'");
  ExpectError("launch:\n  domain_id: 0\n", "", "key 'components'");
}

TEST_F(LaunchConfigTest, DuplicateInstanceName) {
  const Status s = Parse("components:\n  r:\n    type: replay\n  r:\n    type: replay\n");
  // yaml-cpp may reject duplicate keys itself; either way it is an error naming the file.
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find(kFile), std::string::npos) << s.message();
}

TEST_F(LaunchConfigTest, BadYamlNamesFileLineAndComponent) {
  const std::string text =
      "components:\n"
      "  replay:\n"
      "    type: replay\n"
      "    parameters:\n"
      "      rate: [1, 2\n"
      "      file: x\n";
  const Status s = Parse(text);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find(std::string(kFile) + ":"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("syntax"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("'replay'"), std::string::npos) << s.message();

  const Status tab = Parse("components:\n  r:\n\ttype: replay\n");
  ASSERT_FALSE(tab.ok());
  EXPECT_NE(tab.message().find(std::string(kFile) + ":3:"), std::string::npos) << tab.message();
}

TEST_F(LaunchConfigTest, WithoutRegistryAnyTypeIsAccepted) {
  LaunchConfig config;
  EXPECT_TRUE(ParseLaunchConfigText("components:\n  x:\n    type: anything\n", kFile, nullptr,
                                    &config)
                  .ok());
}

TEST_F(LaunchConfigTest, LoadsFilesAndReportsMissingOnes) {
  testing::TempDir dir;
  const std::string path = (dir.path() / "demo.yaml").string();
  {
    std::ofstream out(path);
    out << kValid;
  }
  LaunchConfig config;
  ASSERT_TRUE(LoadLaunchConfig(path, &registry_, &config).ok());
  EXPECT_EQ(config.file, path);
  const Status missing = LoadLaunchConfig(path + ".nope", &registry_, &config);
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.message().find(path + ".nope"), std::string::npos);
}

TEST_F(LaunchConfigTest, ShippedConfigsParse) {
  registry_.Register("ping", [](ComponentContext c) { return std::make_unique<Component>(std::move(c)); });
  registry_.Register("pong", [](ComponentContext c) { return std::make_unique<Component>(std::move(c)); });
  for (const char* name : {"ping_pong.yaml", "ping_pong_multiprocess.yaml"}) {
    const auto path = testing::SourceDir() / "launch_configs" / name;
    LaunchConfig config;
    const Status s = LoadLaunchConfig(path.string(), &registry_, &config);
    EXPECT_TRUE(s.ok()) << s.message();
  }
}

}  // namespace
}  // namespace emloc::runtime
