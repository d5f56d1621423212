#!/usr/bin/env bash
# Creates DDS Security credentials for an EM-LOC deployment (OMG DDS Security 1.1, the builtin
# plugins that Debian's Cyclone DDS ships): one CA (identity and permissions CA), a key and a
# CA-signed certificate per device, a signed governance document (authenticated discovery and
# liveliness, encrypted RTPS messages, read and write access control on every topic), and per
# device a signed permissions document allowing it to publish and subscribe the EM-LOC topics
# (rt/emloc/*) on the given domain.
#
#   scripts/make_security.sh OUTDIR DEVICE [DEVICE...] [--domain N] [--days N]
#                            [--deny-publish DEVICE:TOPIC]... [--expired DEVICE]...
#
#   --days N        validity of the CA (when it is created) and of certificates and permissions
#   --deny-publish  DEVICE may not publish on TOPIC (a DDS topic name, `*` and `?` allowed, e.g.
#                   rt/emloc/*/pose); it still publishes the other rt/emloc/* topics. Cyclone
#                   0.10.2 then refuses to create TOPIC on DEVICE at all, so it cannot read it either
#   --expired       DEVICE's certificate expired yesterday (issued 30 days ago): to check that
#                   a deployment refuses it; never for a real device
# Running it again on OUTDIR keeps the CA (and so every device made earlier) and remakes the
# governance document and the named devices: that is how a device's credentials are renewed
# (its old certificate stays valid until it expires; launch_configs/README.md, DDS Security).
#
# Then set in a launch config:   launch: { domain_id: N, security_dir: OUTDIR, security_identity: DEVICE }
# Keys are written mode 0600. Requires openssl (Debian: openssl).
set -euo pipefail

usage() {
  echo "usage: scripts/make_security.sh OUTDIR DEVICE [DEVICE...] [--domain N] [--days N]" \
       "[--deny-publish DEVICE:TOPIC]... [--expired DEVICE]..." >&2
  exit 2
}
[[ "${1:-}" == "-h" || "${1:-}" == "--help" ]] && { sed -n 2,23p "$0" | sed 's/^# \{0,1\}//'; exit 0; }
[[ $# -ge 2 ]] || usage
out="$1"; shift
devices=(); domain=0; days=3650
declare -A deny_publish=() expired=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --domain) [[ $# -ge 2 && "$2" =~ ^[0-9]+$ && "$2" -le 232 ]] || usage; domain="$2"; shift 2 ;;
    --days) [[ $# -ge 2 && "$2" =~ ^[0-9]+$ ]] || usage; days="$2"; shift 2 ;;
    --deny-publish)
      # The topic goes into XML: no markup characters.
      [[ $# -ge 2 && "$2" =~ ^[A-Za-z0-9_.-]+:[A-Za-z0-9_./*?-]+$ ]] || usage
      deny_publish["${2%%:*}"]+="<topic>${2#*:}</topic>"; shift 2 ;;
    --expired) [[ $# -ge 2 && "$2" =~ ^[A-Za-z0-9_.-]+$ ]] || usage; expired["$2"]=1; shift 2 ;;
    -*) usage ;;
    *) [[ "$1" =~ ^[A-Za-z0-9_.-]+$ ]] || { echo "make_security: error: bad device name '$1' (letters, digits, _ . -)" >&2; exit 2; }
       devices+=("$1"); shift ;;
  esac
done
[[ ${#devices[@]} -ge 1 ]] || usage
for d in "${!deny_publish[@]}" "${!expired[@]}"; do
  [[ " ${devices[*]} " == *" $d "* ]] || { echo "make_security: error: '$d' is not among the devices made now" >&2; exit 2; }
done
command -v openssl >/dev/null || { echo "make_security: error: openssl not found (apt-get install openssl)" >&2; exit 1; }

mkdir -p "$out"
cd "$out"
umask 077
now=$(date -u +%Y-%m-%dT%H:%M:%S)
until=$(date -u -d "+${days} days" +%Y-%m-%dT%H:%M:%S)

if [[ ! -f ca_key.pem ]]; then
  openssl ecparam -name prime256v1 -genkey -noout -out ca_key.pem
  openssl req -x509 -new -key ca_key.pem -sha256 -days "$days" -subj "/O=EM-LOC/CN=EM-LOC deployment CA" -out ca.pem 2>/dev/null
  echo "make_security: CA $out/ca.pem"
fi

cat > governance.xml <<GOV
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id>${domain}</id></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>ENCRYPT</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
GOV
openssl smime -sign -in governance.xml -text -out governance.p7s -signer ca.pem -inkey ca_key.pem

for d in "${devices[@]}"; do
  openssl ecparam -name prime256v1 -genkey -noout -out "${d}_key.pem"
  openssl req -new -key "${d}_key.pem" -subj "/O=EM-LOC/CN=${d}" -out "${d}.csr" 2>/dev/null
  if [[ -n "${expired[$d]:-}" ]]; then
    # openssl x509 -req (3.0) only counts days from now; `openssl ca` takes explicit dates.
    db=$(mktemp -d "ca_db.XXXXXX")
    : > "$db/index.txt"
    openssl rand -hex 8 > "$db/serial"
    cat > "$db/ca.cnf" <<CNF
[ca]
default_ca = expired
[expired]
database = $db/index.txt
new_certs_dir = $db
serial = $db/serial
default_md = sha256
policy = any
unique_subject = no
[any]
commonName = supplied
CNF
    openssl ca -config "$db/ca.cnf" -batch -notext -preserveDN -in "${d}.csr" -cert ca.pem -keyfile ca_key.pem \
      -startdate "$(date -u -d '-30 days' +%Y%m%d%H%M%SZ)" -enddate "$(date -u -d '-1 day' +%Y%m%d%H%M%SZ)" \
      -out "${d}_cert.pem" 2>/dev/null
    rm -rf "$db"
  else
    openssl x509 -req -in "${d}.csr" -CA ca.pem -CAkey ca_key.pem -CAcreateserial -days "$days" -sha256 \
      -out "${d}_cert.pem" 2>/dev/null
  fi
  rm -f "${d}.csr"
  subject=$(openssl x509 -in "${d}_cert.pem" -noout -subject -nameopt RFC2253 | sed 's/^subject=//')
  # Rules apply in document order and the first that matches decides, so the deny rule comes
  # before the allow rule that would otherwise cover the topic.
  deny=""
  if [[ -n "${deny_publish[$d]:-}" ]]; then
    deny="
      <deny_rule>
        <domains><id>${domain}</id></domains>
        <publish><topics>${deny_publish[$d]}</topics></publish>
      </deny_rule>"
  fi
  cat > "permissions_${d}.xml" <<PERM
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="${d}">
      <subject_name>${subject}</subject_name>
      <validity><not_before>${now}</not_before><not_after>${until}</not_after></validity>${deny}
      <allow_rule>
        <domains><id>${domain}</id></domains>
        <publish><topics><topic>rt/emloc/*</topic></topics></publish>
        <subscribe><topics><topic>rt/emloc/*</topic></topics></subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
PERM
  openssl smime -sign -in "permissions_${d}.xml" -text -out "permissions_${d}.p7s" -signer ca.pem -inkey ca_key.pem
  echo "make_security: device ${d}: ${d}_cert.pem, ${d}_key.pem, permissions_${d}.p7s${expired[$d]:+ (expired certificate)}"
done
chmod 0644 ca.pem governance.xml governance.p7s ./*_cert.pem permissions_*.xml permissions_*.p7s
echo "make_security: done (domain ${domain}); keep ca_key.pem offline"
