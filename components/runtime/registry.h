#pragma once

// Component types by name, like rclcpp_components' class loader but without
// plugins: each component's .cc ends with
//
//   EMLOC_REGISTER_COMPONENT(MyComponent, "my_type")
//
// which registers a factory in ComponentRegistry::Global() during static
// initialisation. A linker drops unreferenced objects from static libraries,
// and with them these registrations, so components are built as CMake OBJECT
// libraries with emloc_add_component() and linked whole into emloc_launch by
// emloc_add_launcher() (components/runtime/component.cmake).
//
// Threading: registration happens before main; lookups afterwards are
// read-only. A mutex still guards both, for components loaded later.

#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "emloc/runtime/component.h"

namespace emloc::runtime {

using ComponentFactory = std::function<std::unique_ptr<Component>(ComponentContext)>;

class ComponentRegistry {
 public:
  ComponentRegistry() = default;

  // The process-wide registry EMLOC_REGISTER_COMPONENT fills.
  static ComponentRegistry& Global();

  // False (and the first registration is kept) when `type` is taken or empty.
  bool Register(const std::string& type, ComponentFactory factory);

  bool Has(const std::string& type) const;
  // Registered type names, sorted.
  std::vector<std::string> Types() const;

  // A new component of `type`; nullptr and *error set when the type is unknown
  // or the factory throws.
  std::unique_ptr<Component> Create(const std::string& type, ComponentContext context,
                                    std::string* error) const;

 private:
  mutable std::mutex mutex_;
  std::map<std::string, ComponentFactory> factories_;
};

namespace internal {
// Registers with ComponentRegistry::Global(); logs an error on a duplicate type.
bool RegisterComponent(const std::string& type, ComponentFactory factory);
}  // namespace internal

}  // namespace emloc::runtime

#define EMLOC_REGISTER_COMPONENT_CAT2(a, b) a##b
#define EMLOC_REGISTER_COMPONENT_CAT(a, b) EMLOC_REGISTER_COMPONENT_CAT2(a, b)

// Registers `ClassName` (constructible from ComponentContext) as `type_name`.
// Use once, at namespace scope, at the bottom of the component's .cc.
#define EMLOC_REGISTER_COMPONENT(ClassName, type_name)                                  \
  namespace {                                                                           \
  const bool EMLOC_REGISTER_COMPONENT_CAT(emloc_component_registered_, __LINE__) =      \
      ::emloc::runtime::internal::RegisterComponent(                                    \
          type_name, [](::emloc::runtime::ComponentContext context)                     \
              -> std::unique_ptr<::emloc::runtime::Component> {                         \
            return std::make_unique<ClassName>(std::move(context));                     \
          });                                                                           \
  }
