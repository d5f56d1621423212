#include "emloc/runtime/security.h"

#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <vector>

namespace emloc::runtime {

namespace {

namespace fs = std::filesystem;

struct Files {
  fs::path ca, governance, cert, key, permissions;
};

Files FilesOf(const SecurityOptions& o) {
  const fs::path dir = fs::absolute(o.dir);
  return {dir / "ca.pem", dir / "governance.p7s", dir / (o.identity + "_cert.pem"), dir / (o.identity + "_key.pem"),
          dir / ("permissions_" + o.identity + ".p7s")};
}

// file: URIs must not carry XML metacharacters into the fragment.
bool XmlSafe(const std::string& s) { return s.find_first_of("<>&\"'") == std::string::npos; }

}  // namespace

bool SecurityOptions::Check(std::string* error) const {
  auto fail = [&](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (dir.empty()) return fail("security: dir is not set");
  if (identity.empty()) return fail("security: identity is not set");
  if (!XmlSafe(dir) || !XmlSafe(identity)) return fail("security: dir or identity contains one of < > & \" '");
  const Files f = FilesOf(*this);
  for (const fs::path& p : {f.ca, f.governance, f.cert, f.key, f.permissions}) {
    std::error_code ec;
    if (!fs::is_regular_file(p, ec)) {
      return fail("security: missing " + p.string() + " (create it with scripts/make_security.sh)");
    }
  }
  return true;
}

std::string SecurityConfig(const SecurityOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument(error);
  const Files f = FilesOf(options);
  auto uri = [](const fs::path& p) { return "file:" + p.string(); };
  std::string config;
  if (const char* base = std::getenv("CYCLONEDDS_URI"); base && *base) config = std::string(base) + ",";
  // Library names resolve to Debian's plugin folder (libddsc0debian) or the loader path.
  config += "<CycloneDDS><Domain Id=\"any\"><Security>"
            "<Authentication>"
            "<Library path=\"dds_security_auth\" initFunction=\"init_authentication\" "
            "finalizeFunction=\"finalize_authentication\"/>"
            "<IdentityCertificate>" + uri(f.cert) + "</IdentityCertificate>"
            "<PrivateKey>" + uri(f.key) + "</PrivateKey>"
            "<IdentityCA>" + uri(f.ca) + "</IdentityCA>"
            "</Authentication>"
            "<AccessControl>"
            "<Library path=\"dds_security_ac\" initFunction=\"init_access_control\" "
            "finalizeFunction=\"finalize_access_control\"/>"
            "<PermissionsCA>" + uri(f.ca) + "</PermissionsCA>"
            "<Governance>" + uri(f.governance) + "</Governance>"
            "<Permissions>" + uri(f.permissions) + "</Permissions>"
            "</AccessControl>"
            "<Cryptographic>"
            "<Library path=\"dds_security_crypto\" initFunction=\"init_crypto\" finalizeFunction=\"finalize_crypto\"/>"
            "</Cryptographic>"
            "</Security></Domain></CycloneDDS>";
  return config;
}

}  // namespace emloc::runtime
