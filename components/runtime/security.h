#pragma once

// DDS Security (OMG DDS Security 1.1) with the builtin plugins of Cyclone DDS: authentication
// (PKI, X.509 identities signed by the deployment CA), access control (signed governance and
// permissions documents) and cryptography (AES-GCM). The credentials come from
// scripts/make_security.sh, one folder per deployment:
//   DIR/ca.pem  DIR/governance.p7s  DIR/<identity>_cert.pem  DIR/<identity>_key.pem
//   DIR/permissions_<identity>.p7s
// A participant created with SecurityConfig() joins only domains governed by that CA; a
// participant without valid credentials is not authenticated by the others and neither sees
// nor decrypts their topics.

#include <string>

namespace emloc::runtime {

struct SecurityOptions {
  std::string dir;       // credentials folder (scripts/make_security.sh OUTDIR)
  std::string identity;  // the device name given to make_security.sh
  // True when both are set and every credential file exists; otherwise names what is missing.
  bool Check(std::string* error) const;
};

// The Cyclone DDS configuration for Participant(domain, config): the process-wide
// configuration (CYCLONEDDS_URI, when set, e.g. the loopback config) followed by a <Security>
// fragment naming the identity's files. Throws std::invalid_argument when Check() fails.
std::string SecurityConfig(const SecurityOptions& options);

}  // namespace emloc::runtime
