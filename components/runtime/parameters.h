#pragma once

// Typed access to one component's `parameters:` block of a launch config (the
// ROS 2 `ros__parameters:` of a node). A component reads what it knows in
// OnConfigure, fills its XxxOptions and calls Check(); the base class then calls
// CheckAllUsed(), so a misspelt key is an error instead of a silently ignored
// setting. Every error message names the file, the component and the key:
//   launch_configs/demo.yaml:12: component 'replay': parameter 'rate': expected a number, got 'fast'
//
// Values are scalars or flat sequences of scalars; a nested map is accepted by
// the parser (a component may reject it) but no Get() overload reads it.
// Not thread-safe: used from the launcher thread during Configure.

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "emloc/runtime/lifecycle.h"

namespace YAML {
class Node;
}

namespace emloc::runtime {

class Parameters {
 public:
  // Empty parameters, as for a component without a `parameters:` block.
  Parameters() = default;
  Parameters(std::string file, std::string component);

  // Reads a `parameters:` map node. On error (not a map, duplicate key) returns
  // false and sets `error`; `line` of each key is kept for later messages.
  static bool FromYaml(const YAML::Node& node, const std::string& file,
                       const std::string& component, Parameters* parameters,
                       std::string* error);

  // Parses a YAML mapping given as text (tests, command-line overrides).
  static bool FromYamlText(const std::string& text, const std::string& file,
                           const std::string& component, Parameters* parameters,
                           std::string* error);

  // Sets or replaces a scalar value, e.g. from code or a test.
  void SetScalar(const std::string& key, const std::string& value);
  void SetSequence(const std::string& key, const std::vector<std::string>& values);

  // The file and component that error messages name.
  void SetOrigin(const std::string& file, const std::string& component) {
    file_ = file;
    component_ = component;
  }

  bool Has(const std::string& key) const;
  std::vector<std::string> Keys() const;

  // Optional keys: true and `value` set when the key is present and well typed;
  // false and `value` untouched when it is absent (no error) or badly typed
  // (the error is recorded in status()).
  bool Get(const std::string& key, bool* value);
  bool Get(const std::string& key, int64_t* value);
  bool Get(const std::string& key, int* value);
  bool Get(const std::string& key, double* value);
  bool Get(const std::string& key, std::string* value);
  bool Get(const std::string& key, std::vector<double>* value);
  bool Get(const std::string& key, std::vector<std::string>* value);

  // Required keys: as Get(), but an absent key is an error too.
  template <typename T>
  bool Require(const std::string& key, T* value) {
    if (!Has(key)) {
      MarkUsed(key);
      AddError(key, "required parameter is missing");
      return false;
    }
    return Get(key, value);
  }

  // Records an error for `key` with the usual prefix; for checks a component
  // makes itself (e.g. XxxOptions::Check() failing on that key).
  void AddError(const std::string& key, const std::string& what);

  // Forgets what was read and every error, so a component can be configured
  // again after a failed Configure (Component::Configure calls it first).
  void ResetUsage();

  // Error for every key nobody asked for (call after the component read its
  // keys); also included in status() afterwards.
  Status CheckAllUsed();

  // Ok, or the first recorded error, with a count of any further ones.
  Status status() const;
  const std::vector<std::string>& errors() const { return errors_; }

  // "file:line: component 'name': parameter 'key'" -- the prefix of messages.
  std::string Where(const std::string& key) const;

  const std::string& file() const { return file_; }
  const std::string& component() const { return component_; }

 private:
  enum class Kind { kNull, kScalar, kSequence, kMap };
  struct Entry {
    Kind kind = Kind::kNull;
    std::string scalar;
    std::vector<std::string> items;
    // Each item of a sequence must be a scalar; false when one is not.
    bool items_are_scalars = true;
    int line = 0;  // 1-based; 0 when unknown
    bool used = false;
  };

  // The entry for `key` when present (marks it used), else nullptr.
  const Entry* Find(const std::string& key);
  void MarkUsed(const std::string& key);
  std::string Describe(const Entry& entry) const;
  template <typename T, typename Parse>
  bool GetScalar(const std::string& key, const char* expected, Parse parse, T* value);
  template <typename T, typename Parse>
  bool GetSequence(const std::string& key, const char* expected, Parse parse,
                   std::vector<T>* value);

  std::string file_;
  std::string component_;
  std::map<std::string, Entry> entries_;
  std::vector<std::string> asked_;  // keys asked for but absent (for hints)
  std::vector<std::string> errors_;
};

// Strict scalar parsers shared with the launch config (whole string, no trailing text).
bool ParseBool(const std::string& text, bool* value);
bool ParseInt64(const std::string& text, int64_t* value);
bool ParseDouble(const std::string& text, double* value);

}  // namespace emloc::runtime
