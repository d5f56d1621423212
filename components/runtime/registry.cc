#include "emloc/runtime/registry.h"

#include <exception>

namespace emloc::runtime {

ComponentRegistry& ComponentRegistry::Global() {
  // Function-local, so registrations from other translation units' static
  // initialisers find it constructed whatever the initialisation order; never
  // destroyed, so no static destructor can outlive it.
  static ComponentRegistry* registry = new ComponentRegistry();
  return *registry;
}

bool ComponentRegistry::Register(const std::string& type, ComponentFactory factory) {
  if (type.empty() || !factory) return false;
  std::lock_guard<std::mutex> lock(mutex_);
  return factories_.emplace(type, std::move(factory)).second;
}

bool ComponentRegistry::Has(const std::string& type) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return factories_.count(type) != 0;
}

std::vector<std::string> ComponentRegistry::Types() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<std::string> types;
  for (const auto& kv : factories_) types.push_back(kv.first);
  return types;
}

std::unique_ptr<Component> ComponentRegistry::Create(const std::string& type,
                                                     ComponentContext context,
                                                     std::string* error) const {
  ComponentFactory factory;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = factories_.find(type);
    if (it == factories_.end()) {
      if (error != nullptr) *error = "unknown component type '" + type + "'";
      return nullptr;
    }
    factory = it->second;
  }
  const std::string name = context.name;
  try {
    auto component = factory(std::move(context));
    if (!component && error != nullptr) {
      *error = "component '" + name + "': factory for '" + type + "' returned nothing";
    }
    return component;
  } catch (const std::exception& e) {
    if (error != nullptr) *error = "component '" + name + "': construction failed: " + e.what();
  } catch (...) {
    if (error != nullptr) *error = "component '" + name + "': construction failed";
  }
  return nullptr;
}

namespace internal {

bool RegisterComponent(const std::string& type, ComponentFactory factory) {
  const bool ok = ComponentRegistry::Global().Register(type, std::move(factory));
  if (!ok) {
    Log(LogLevel::kError, "registry",
        "component type '" + type + "' registered twice (or empty); keeping the first");
  }
  return ok;
}

}  // namespace internal
}  // namespace emloc::runtime
