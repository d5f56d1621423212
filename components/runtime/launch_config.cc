#include "emloc/runtime/launch_config.h"

#include <fstream>
#include <set>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "emloc/runtime/registry.h"

namespace emloc::runtime {
namespace {

constexpr uint32_t kMaxDomainId = 232;  // DDSI port mapping limit with default settings

std::string At(const std::string& file, const YAML::Mark& mark) {
  if (mark.is_null()) return file;
  return file + ":" + std::to_string(mark.line + 1);
}

std::string Shown(const YAML::Node& node) {
  if (node.IsNull()) return "no value";
  if (node.IsSequence()) return "a list";
  if (node.IsMap()) return "a map";
  return "'" + node.Scalar() + "'";
}

bool ValidName(const std::string& name) {
  if (name.empty()) return false;
  for (char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_';
    if (!ok) return false;
  }
  return true;
}

// For a syntax error: the component block the broken line is in, found from
// the text since the YAML tree is not available. Empty when not inside one.
std::string ComponentAroundLine(const std::string& text, int error_line) {
  std::istringstream lines(text);
  std::string line;
  std::string component;
  bool in_components = false;
  int component_indent = -1;
  for (int n = 0; n <= error_line && std::getline(lines, line); ++n) {
    const size_t indent = line.find_first_not_of(' ');
    if (indent == std::string::npos || line[indent] == '#') continue;
    const size_t colon = line.find(':', indent);
    const std::string key =
        colon == std::string::npos ? std::string() : line.substr(indent, colon - indent);
    if (indent == 0) {
      in_components = key == "components";
      component.clear();
      component_indent = -1;
      continue;
    }
    if (!in_components) continue;
    if (component_indent < 0) component_indent = static_cast<int>(indent);
    if (static_cast<int>(indent) == component_indent && !key.empty()) component = key;
  }
  return component;
}

class Parser {
 public:
  Parser(std::string file, const ComponentRegistry* registry)
      : file_(std::move(file)), registry_(registry) {}

  Status Parse(const std::string& text, LaunchConfig* out) {
    YAML::Node root;
    try {
      root = YAML::Load(text);
    } catch (const YAML::Exception& e) {
      std::string msg = file_ + ":" + std::to_string(e.mark.line + 1) + ":" +
                        std::to_string(e.mark.column + 1) + ": YAML syntax error: " + e.msg;
      const std::string component = ComponentAroundLine(text, e.mark.line);
      if (!component.empty()) msg += " (in component '" + component + "')";
      return Status::Error(msg);
    }
    try {
      return ParseRoot(root, out);
    } catch (const YAML::Exception& e) {
      // Conversions are checked before use; this is a last line of defence.
      return Status::Error(At(file_, e.mark) + ": " + e.msg);
    }
  }

 private:
  Status ParseRoot(const YAML::Node& root, LaunchConfig* out) {
    LaunchConfig config;
    config.file = file_;
    if (!root.IsMap()) {
      return Status::Error(file_ + ": a launch config is a map with 'components:' (and optionally 'launch:')");
    }
    YAML::Node components;
    for (const auto& kv : root) {
      const std::string key = kv.first.Scalar();
      if (key == "launch") {
        Status s = ParseLaunch(kv.second, &config);
        if (!s.ok()) return s;
      } else if (key == "components") {
        components = kv.second;
      } else {
        return Status::Error(At(file_, kv.first.Mark()) + ": key '" + key +
                             "': unknown top-level key (expected launch, components)");
      }
    }
    if (!components.IsDefined() || components.IsNull()) {
      return Status::Error(file_ + ": key 'components': missing; list at least one component");
    }
    if (!components.IsMap()) {
      return Status::Error(At(file_, components.Mark()) +
                           ": key 'components': expected a map of instance name: block, got " +
                           Shown(components));
    }
    std::set<std::string> names;
    for (const auto& kv : components) {
      const std::string name = kv.first.Scalar();
      if (!ValidName(name)) {
        return Status::Error(At(file_, kv.first.Mark()) + ": component '" + name +
                             "': instance names use letters, digits and '_'");
      }
      if (!names.insert(name).second) {
        return Status::Error(At(file_, kv.first.Mark()) + ": component '" + name +
                             "': duplicate instance name");
      }
      ComponentConfig component;
      component.name = name;
      component.line = kv.first.Mark().is_null() ? 0 : kv.first.Mark().line + 1;
      Status s = ParseComponent(kv.second, kv.first.Mark(), &component);
      if (!s.ok()) return s;
      config.components.push_back(std::move(component));
    }
    if (config.components.empty()) {
      return Status::Error(file_ + ": key 'components': empty; list at least one component");
    }
    *out = std::move(config);
    return Status::Ok();
  }

  Status ParseLaunch(const YAML::Node& node, LaunchConfig* config) {
    if (node.IsNull()) return Status::Ok();
    if (!node.IsMap()) {
      return Status::Error(At(file_, node.Mark()) + ": key 'launch': expected a map, got " +
                           Shown(node));
    }
    for (const auto& kv : node) {
      const std::string key = kv.first.Scalar();
      const std::string where = At(file_, kv.first.Mark()) + ": launch: key '" + key + "'";
      const YAML::Node& value = kv.second;
      if (key == "domain_id") {
        int64_t domain = -1;
        if (!value.IsScalar() || !ParseInt64(value.Scalar(), &domain) || domain < 0 ||
            domain > kMaxDomainId) {
          return Status::Error(where + ": expected an integer in [0, " +
                               std::to_string(kMaxDomainId) + "], got " + Shown(value));
        }
        config->domain_id = static_cast<uint32_t>(domain);
      } else if (key == "shutdown_timeout_s") {
        double timeout = 0.0;
        if (!value.IsScalar() || !ParseDouble(value.Scalar(), &timeout) || timeout <= 0.0 ||
            timeout > 3600.0) {
          return Status::Error(where + ": expected a number of seconds in (0, 3600], got " +
                               Shown(value));
        }
        config->shutdown_timeout_s = timeout;
      } else if (key == "log_level") {
        LogLevel level;
        if (!value.IsScalar() || !ParseLogLevel(value.Scalar(), &level)) {
          return Status::Error(where + ": expected debug, info, warn or error, got " +
                               Shown(value));
        }
        config->log_level = value.Scalar();
      } else if (key == "security_dir" || key == "security_identity") {
        if (!value.IsScalar() || value.Scalar().empty()) {
          return Status::Error(where + ": expected a non-empty string, got " + Shown(value));
        }
        (key == "security_dir" ? config->security_dir : config->security_identity) = value.Scalar();
      } else {
        return Status::Error(where +
                             ": unknown key (expected domain_id, shutdown_timeout_s, log_level, security_dir, "
                             "security_identity)");
      }
    }
    if (config->security_dir.empty() != config->security_identity.empty()) {
      return Status::Error(At(file_, node.Mark()) + ": launch: security_dir and security_identity go together");
    }
    if (!config->security_dir.empty() && !config->domain_id) {
      return Status::Error(At(file_, node.Mark()) + ": launch: security_dir needs an explicit domain_id");
    }
    return Status::Ok();
  }

  Status ParseComponent(const YAML::Node& node, const YAML::Mark& name_mark,
                        ComponentConfig* component) {
    const std::string prefix = ": component '" + component->name + "'";
    if (!node.IsMap()) {
      return Status::Error(At(file_, name_mark) + prefix +
                           ": expected a block with 'type:' (and process, device_id, parameters), got " +
                           Shown(node));
    }
    bool has_type = false;
    for (const auto& kv : node) {
      const std::string key = kv.first.Scalar();
      const std::string where = At(file_, kv.first.Mark()) + prefix + ": key '" + key + "'";
      const YAML::Node& value = kv.second;
      auto scalar = [&](std::string* out) -> Status {
        if (!value.IsScalar() || value.Scalar().empty()) {
          return Status::Error(where + ": expected a string, got " + Shown(value));
        }
        *out = value.Scalar();
        return Status::Ok();
      };
      if (key == "type") {
        Status s = scalar(&component->type);
        if (!s.ok()) return s;
        if (registry_ != nullptr && !registry_->Has(component->type)) {
          std::string known;
          for (const auto& t : registry_->Types()) known += (known.empty() ? "" : ", ") + t;
          return Status::Error(where + ": unknown component type '" + component->type +
                               "' (registered: " + (known.empty() ? "none" : known) + ")");
        }
        has_type = true;
      } else if (key == "process") {
        Status s = scalar(&component->process);
        if (!s.ok()) return s;
        if (!ValidName(component->process)) {
          return Status::Error(where + ": process names use letters, digits and '_', got '" +
                               component->process + "'");
        }
      } else if (key == "device_id") {
        Status s = scalar(&component->device_id);
        if (!s.ok()) return s;
      } else if (key == "parameters") {
        std::string error;
        if (!Parameters::FromYaml(value, file_, component->name, &component->parameters, &error)) {
          return Status::Error(error);
        }
      } else {
        return Status::Error(where + ": unknown key (expected type, process, device_id, parameters)");
      }
    }
    if (!has_type) {
      return Status::Error(At(file_, name_mark) + prefix + ": key 'type': missing (the registered component type)");
    }
    // Parameters read without a `parameters:` block still name file and component.
    if (component->parameters.component().empty()) {
      component->parameters.SetOrigin(file_, component->name);
    }
    return Status::Ok();
  }

  const std::string file_;
  const ComponentRegistry* registry_;
};

}  // namespace

std::vector<std::string> LaunchConfig::ProcessNames() const {
  std::vector<std::string> names;
  for (const auto& c : components) {
    bool seen = false;
    for (const auto& n : names) seen = seen || n == c.process;
    if (!seen) names.push_back(c.process);
  }
  return names;
}

std::vector<const ComponentConfig*> LaunchConfig::ComponentsOf(const std::string& process) const {
  std::vector<const ComponentConfig*> result;
  for (const auto& c : components) {
    if (c.process == process) result.push_back(&c);
  }
  return result;
}

Status ParseLaunchConfigText(const std::string& text, const std::string& file,
                             const ComponentRegistry* registry, LaunchConfig* config) {
  return Parser(file, registry).Parse(text, config);
}

Status ParseLaunchConfig(std::istream& in, const std::string& file,
                         const ComponentRegistry* registry, LaunchConfig* config) {
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) return Status::Error(file + ": cannot read");
  return ParseLaunchConfigText(text.str(), file, registry, config);
}

Status LoadLaunchConfig(const std::string& path, const ComponentRegistry* registry,
                        LaunchConfig* config) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::Error(path + ": cannot open launch config");
  return ParseLaunchConfig(in, path, registry, config);
}

}  // namespace emloc::runtime
