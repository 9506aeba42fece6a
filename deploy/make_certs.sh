#!/usr/bin/env bash
# Make a private certificate authority and one certificate per process for Zenoh mutual TLS
# (deploy/zenoh/tls-*.json5).
#
#   deploy/make_certs.sh OUT_DIR [NAME[=SAN,SAN...]]...
#
# Default names: motion vision camera. Each certificate's common name (CN) is the process name,
# which the access-control list of the tls-*.json5 files matches (`cert_common_names`). Every
# certificate carries the subject alternative names DNS:<name>, DNS:localhost, IP:127.0.0.1, plus
# the ones given after '=' — the address the *other* side connects to must be among them, e.g.
#
#   deploy/make_certs.sh /etc/stepstone/tls motion=IP:192.0.2.10 vision=IP:192.0.2.20 camera
#
# Writes OUT_DIR/ca.pem, OUT_DIR/ca-key.pem, OUT_DIR/<name>.pem, OUT_DIR/<name>-key.pem (private
# keys mode 0600, EC P-256, PKCS#8). Copy to each host only its own <name>.pem / <name>-key.pem
# and ca.pem; keep ca-key.pem off the robot. Existing files are never overwritten: an existing CA
# is reused to sign new names. Never commit the output.
set -euo pipefail

if [ $# -lt 1 ] || [ "${1:-}" = "-h" ] || [ "${1:-}" = "--help" ]; then
  sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
command -v openssl >/dev/null || { echo "make_certs: openssl not found" >&2; exit 1; }

OUT=$1
shift
if [ $# -eq 0 ]; then set -- motion vision camera; fi
DAYS=${STEPSTONE_CERT_DAYS:-825}

umask 077
mkdir -p "$OUT"
chmod 700 "$OUT"

if [ ! -f "$OUT/ca.pem" ]; then
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$OUT/ca-key.pem" 2>/dev/null
  openssl req -x509 -new -key "$OUT/ca-key.pem" -sha256 -days "$DAYS" \
    -subj "/O=stepstone/CN=stepstone test CA" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$OUT/ca.pem"
  chmod 644 "$OUT/ca.pem"
  echo "make_certs: CA $OUT/ca.pem"
fi

for spec in "$@"; do
  name=${spec%%=*}
  extra=""
  if [ "$spec" != "$name" ]; then extra=",${spec#*=}"; fi
  if ! [[ "$name" =~ ^[A-Za-z0-9][A-Za-z0-9._-]*$ ]]; then
    echo "make_certs: bad name '$name' (letters, digits, . _ - only)" >&2
    exit 2
  fi
  if [ -f "$OUT/$name.pem" ]; then
    echo "make_certs: $OUT/$name.pem exists, kept"
    continue
  fi
  ext=$(mktemp)
  trap 'rm -f "$ext" "$OUT/$name.csr"' EXIT
  cat >"$ext" <<EOF
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=DNS:$name,DNS:localhost,IP:127.0.0.1$extra
EOF
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$OUT/$name-key.pem" 2>/dev/null
  openssl req -new -key "$OUT/$name-key.pem" -subj "/O=stepstone/CN=$name" -out "$OUT/$name.csr"
  openssl x509 -req -in "$OUT/$name.csr" -CA "$OUT/ca.pem" -CAkey "$OUT/ca-key.pem" \
    -CAcreateserial -CAserial "$OUT/ca.srl" -days "$DAYS" -sha256 -extfile "$ext" \
    -out "$OUT/$name.pem" 2>/dev/null
  chmod 644 "$OUT/$name.pem"
  chmod 600 "$OUT/$name-key.pem"
  rm -f "$ext" "$OUT/$name.csr"
  trap - EXIT
  echo "make_certs: $OUT/$name.pem (CN=$name, SAN DNS:$name,DNS:localhost,IP:127.0.0.1$extra)"
done
