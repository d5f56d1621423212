#include "emloc/runtime/parameters.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <climits>
#include <cmath>
#include <cstdlib>

#include <yaml-cpp/yaml.h>

namespace emloc::runtime {
namespace {

std::string Quote(const std::string& text) {
  constexpr size_t kMaxShown = 40;
  if (text.size() > kMaxShown) return "'" + text.substr(0, kMaxShown) + "...'";
  return "'" + text + "'";
}

}  // namespace

bool ParseBool(const std::string& text, bool* value) {
  // The YAML 1.1 spellings people write in configs; "1"/"0" are numbers.
  static const char* const kTrue[] = {"true", "True", "TRUE", "yes", "Yes", "YES", "on", "On", "ON"};
  static const char* const kFalse[] = {"false", "False", "FALSE", "no", "No", "NO", "off", "Off", "OFF"};
  for (const char* t : kTrue) {
    if (text == t) { *value = true; return true; }
  }
  for (const char* f : kFalse) {
    if (text == f) { *value = false; return true; }
  }
  return false;
}

bool ParseInt64(const std::string& text, int64_t* value) {
  if (text.empty() || std::isspace(static_cast<unsigned char>(text[0]))) return false;
  errno = 0;
  char* end = nullptr;
  const long long parsed = std::strtoll(text.c_str(), &end, 10);
  if (errno == ERANGE || end != text.c_str() + text.size()) return false;
  *value = static_cast<int64_t>(parsed);
  return true;
}

bool ParseDouble(const std::string& text, double* value) {
  if (text.empty() || std::isspace(static_cast<unsigned char>(text[0]))) return false;
  if (text == ".inf" || text == ".Inf" || text == "+.inf") { *value = HUGE_VAL; return true; }
  if (text == "-.inf" || text == "-.Inf") { *value = -HUGE_VAL; return true; }
  errno = 0;
  char* end = nullptr;
  const double parsed = std::strtod(text.c_str(), &end);
  // NaN is never a meaningful setting, and strtod's "inf"/"nan" spellings are not YAML.
  if (errno == ERANGE || end != text.c_str() + text.size() || !std::isfinite(parsed)) return false;
  *value = parsed;
  return true;
}

Parameters::Parameters(std::string file, std::string component)
    : file_(std::move(file)), component_(std::move(component)) {}

bool Parameters::FromYaml(const YAML::Node& node, const std::string& file,
                          const std::string& component, Parameters* parameters,
                          std::string* error) {
  Parameters result(file, component);
  auto where = [&](const YAML::Mark& mark) {
    return file + (mark.is_null() ? std::string() : ":" + std::to_string(mark.line + 1)) +
           ": component '" + component + "'";
  };
  if (node.IsNull()) {
    *parameters = std::move(result);
    return true;
  }
  if (!node.IsMap()) {
    *error = where(node.Mark()) + ": 'parameters' must be a map of key: value";
    return false;
  }
  for (const auto& kv : node) {
    if (!kv.first.IsScalar()) {
      *error = where(kv.first.Mark()) + ": parameter keys must be plain names";
      return false;
    }
    const std::string key = kv.first.Scalar();
    if (result.entries_.count(key) != 0) {
      *error = where(kv.first.Mark()) + ": parameter '" + key + "': duplicate key";
      return false;
    }
    Entry entry;
    entry.line = kv.first.Mark().is_null() ? 0 : kv.first.Mark().line + 1;
    const YAML::Node& value = kv.second;
    if (value.IsNull()) {
      entry.kind = Kind::kNull;
    } else if (value.IsScalar()) {
      entry.kind = Kind::kScalar;
      entry.scalar = value.Scalar();
    } else if (value.IsSequence()) {
      entry.kind = Kind::kSequence;
      for (const auto& item : value) {
        if (item.IsScalar()) {
          entry.items.push_back(item.Scalar());
        } else {
          entry.items_are_scalars = false;
        }
      }
    } else {
      entry.kind = Kind::kMap;
    }
    result.entries_.emplace(key, std::move(entry));
  }
  *parameters = std::move(result);
  return true;
}

bool Parameters::FromYamlText(const std::string& text, const std::string& file,
                              const std::string& component, Parameters* parameters,
                              std::string* error) {
  YAML::Node node;
  try {
    node = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    *error = file + ":" + std::to_string(e.mark.line + 1) + ": component '" + component +
             "': YAML syntax error: " + e.msg;
    return false;
  }
  return FromYaml(node, file, component, parameters, error);
}

void Parameters::SetScalar(const std::string& key, const std::string& value) {
  Entry entry;
  entry.kind = Kind::kScalar;
  entry.scalar = value;
  entries_[key] = std::move(entry);
}

void Parameters::SetSequence(const std::string& key, const std::vector<std::string>& values) {
  Entry entry;
  entry.kind = Kind::kSequence;
  entry.items = values;
  entries_[key] = std::move(entry);
}

bool Parameters::Has(const std::string& key) const { return entries_.count(key) != 0; }

std::vector<std::string> Parameters::Keys() const {
  std::vector<std::string> keys;
  for (const auto& kv : entries_) keys.push_back(kv.first);
  return keys;
}

void Parameters::MarkUsed(const std::string& key) {
  auto it = entries_.find(key);
  if (it != entries_.end()) {
    it->second.used = true;
  } else if (std::find(asked_.begin(), asked_.end(), key) == asked_.end()) {
    asked_.push_back(key);
  }
}

const Parameters::Entry* Parameters::Find(const std::string& key) {
  MarkUsed(key);
  auto it = entries_.find(key);
  return it == entries_.end() ? nullptr : &it->second;
}

std::string Parameters::Where(const std::string& key) const {
  std::string where = file_.empty() ? std::string("<parameters>") : file_;
  auto it = entries_.find(key);
  if (it != entries_.end() && it->second.line > 0) where += ":" + std::to_string(it->second.line);
  return where + ": component '" + component_ + "': parameter '" + key + "'";
}

void Parameters::AddError(const std::string& key, const std::string& what) {
  errors_.push_back(Where(key) + ": " + what);
}

std::string Parameters::Describe(const Entry& entry) const {
  switch (entry.kind) {
    case Kind::kNull: return "no value";
    case Kind::kScalar: return Quote(entry.scalar);
    case Kind::kSequence: return "a list";
    case Kind::kMap: return "a map";
  }
  return "?";
}

template <typename T, typename Parse>
bool Parameters::GetScalar(const std::string& key, const char* expected, Parse parse, T* value) {
  const Entry* entry = Find(key);
  if (entry == nullptr) return false;
  T parsed{};
  if (entry->kind != Kind::kScalar || !parse(entry->scalar, &parsed)) {
    AddError(key, std::string("expected ") + expected + ", got " + Describe(*entry));
    return false;
  }
  *value = parsed;
  return true;
}

template <typename T, typename Parse>
bool Parameters::GetSequence(const std::string& key, const char* expected, Parse parse,
                             std::vector<T>* value) {
  const Entry* entry = Find(key);
  if (entry == nullptr) return false;
  if (entry->kind != Kind::kSequence || !entry->items_are_scalars) {
    AddError(key, std::string("expected a list of ") + expected + ", got " +
                      (entry->kind == Kind::kSequence ? "a nested list" : Describe(*entry)));
    return false;
  }
  std::vector<T> parsed(entry->items.size());
  for (size_t i = 0; i < entry->items.size(); ++i) {
    if (!parse(entry->items[i], &parsed[i])) {
      AddError(key, "item " + std::to_string(i) + ": expected " + expected + ", got " +
                        Quote(entry->items[i]));
      return false;
    }
  }
  *value = std::move(parsed);
  return true;
}

bool Parameters::Get(const std::string& key, bool* value) {
  return GetScalar(key, "true or false", ParseBool, value);
}

bool Parameters::Get(const std::string& key, int64_t* value) {
  return GetScalar(key, "an integer", ParseInt64, value);
}

bool Parameters::Get(const std::string& key, int* value) {
  auto parse_int = [](const std::string& text, int* out) {
    int64_t wide = 0;
    if (!ParseInt64(text, &wide) || wide < INT_MIN || wide > INT_MAX) return false;
    *out = static_cast<int>(wide);
    return true;
  };
  return GetScalar(key, "a 32-bit integer", parse_int, value);
}

bool Parameters::Get(const std::string& key, double* value) {
  return GetScalar(key, "a number", ParseDouble, value);
}

bool Parameters::Get(const std::string& key, std::string* value) {
  auto parse_string = [](const std::string& text, std::string* out) {
    *out = text;
    return true;
  };
  return GetScalar(key, "a string", parse_string, value);
}

bool Parameters::Get(const std::string& key, std::vector<double>* value) {
  return GetSequence(key, "numbers", ParseDouble, value);
}

bool Parameters::Get(const std::string& key, std::vector<std::string>* value) {
  auto parse_string = [](const std::string& text, std::string* out) {
    *out = text;
    return true;
  };
  return GetSequence(key, "strings", parse_string, value);
}

void Parameters::ResetUsage() {
  for (auto& kv : entries_) kv.second.used = false;
  asked_.clear();
  errors_.clear();
}

Status Parameters::CheckAllUsed() {
  std::string known;
  for (const auto& kv : entries_) {
    if (kv.second.used) known += (known.empty() ? "" : ", ") + kv.first;
  }
  for (const auto& key : asked_) known += (known.empty() ? "" : ", ") + key;
  for (const auto& kv : entries_) {
    if (kv.second.used) continue;
    AddError(kv.first, "unknown parameter" +
                           (known.empty() ? std::string(" (this component takes none)")
                                          : " (known: " + known + ")"));
    // Reported once, even if CheckAllUsed() is called again.
    entries_[kv.first].used = true;
  }
  return status();
}

Status Parameters::status() const {
  if (errors_.empty()) return Status::Ok();
  // One line, so an executable can print it as its one error line; errors() has all.
  std::string message = errors_.front();
  if (errors_.size() > 1) {
    message += " (and " + std::to_string(errors_.size() - 1) + " more)";
  }
  return Status::Error(message);
}

}  // namespace emloc::runtime
