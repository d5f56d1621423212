#include "tools/eval/eval_settings.h"

#include <cmath>
#include <cstdlib>

namespace emloc::eval {

namespace {

bool Split(const std::string& text, std::string* key, std::string* value) {
  const size_t eq = text.find('=');
  if (eq == std::string::npos) return false;
  *key = text.substr(0, eq);
  *value = text.substr(eq + 1);
  return true;
}

}  // namespace

const CLI::Validator kKeyValue(
    [](std::string& text) -> std::string {
      return text.find('=') == std::string::npos ? "needs key=value, got '" + text + "'" : std::string();
    },
    "");

bool ParseSettings(const std::vector<std::string>& texts, std::vector<Setting>* settings, std::string* error) {
  settings->clear();
  for (const std::string& t : texts) {
    Setting s;
    if (!Split(t, &s.key, &s.text)) {
      *error = "--set needs key=value, got '" + t + "'";
      return false;
    }
    char* end = nullptr;
    s.value = std::strtod(s.text.c_str(), &end);
    if (end == s.text.c_str() || *end != '\0' || !std::isfinite(s.value)) {
      *error = "--set " + s.key + ": not a number";
      return false;
    }
    settings->push_back(std::move(s));
  }
  return true;
}

tools::Json SettingsJson(const std::vector<std::string>& texts) {
  tools::Json j = tools::Json::object();
  std::string key, value;
  for (const std::string& t : texts) {
    if (Split(t, &key, &value)) j[key] = value;
  }
  return j;
}

}  // namespace emloc::eval
