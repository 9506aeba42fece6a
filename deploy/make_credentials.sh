#!/usr/bin/env bash
# Make the Zenoh user/password dictionary and ready-to-use copies of deploy/zenoh/auth-*.json5 and
# acl-*.json5 with the passwords filled in (the committed files hold placeholders only).
#
#   deploy/make_credentials.sh OUT_DIR
#
# Writes OUT_DIR/users.txt (`<user>:<password>` per line, users motion, vision, camera, observer,
# operator, random 128-bit hex passwords) and OUT_DIR/<file>.json5 for every auth-*/acl-* file, with
# "@<user>_password@" replaced by that user's password and /etc/stepstone/zenoh/ by OUT_DIR/.
# Everything is mode 0600 in a 0700 directory. An existing users.txt is kept (its passwords are
# reused), so re-running after a `git pull` only refreshes the rendered files. Copy OUT_DIR to
# both PCs (e.g. /etc/stepstone/zenoh); never commit it.
set -euo pipefail

if [ $# -ne 1 ] || [ "$1" = "-h" ] || [ "$1" = "--help" ]; then
  sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
command -v openssl >/dev/null || { echo "make_credentials: openssl not found" >&2; exit 1; }
HERE=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$1"
OUT=$(cd "$1" && pwd)
USERS="motion vision camera observer operator"

umask 077
chmod 700 "$OUT"
if [ ! -f "$OUT/users.txt" ]; then
  for u in $USERS; do
    echo "$u:$(openssl rand -hex 16)"
  done >"$OUT/users.txt"
  echo "make_credentials: $OUT/users.txt (new passwords)"
else
  echo "make_credentials: $OUT/users.txt exists, passwords kept"
  for u in $USERS; do  # a file from before a user was added (operator): that user only is new
    if ! grep -qE "^$u:" "$OUT/users.txt"; then
      echo "$u:$(openssl rand -hex 16)" >>"$OUT/users.txt"
      echo "make_credentials: added user $u"
    fi
  done
fi
chmod 600 "$OUT/users.txt"

args=()
for u in $USERS; do
  pw=$(grep -E "^$u:" "$OUT/users.txt" | head -n1 | cut -d: -f2-)
  if ! [[ "$pw" =~ ^[A-Za-z0-9._-]+$ ]]; then
    echo "make_credentials: no usable password for '$u' in $OUT/users.txt" >&2
    exit 1
  fi
  args+=(-e "s|@${u}_password@|${pw}|g")
done
case "$OUT" in
  *'|'* | *'&'* | *'\'*) echo "make_credentials: OUT_DIR may not contain | & \\" >&2; exit 2 ;;
esac
args+=(-e "s|/etc/stepstone/zenoh/|${OUT}/|g")

for f in "$HERE"/zenoh/auth-*.json5 "$HERE"/zenoh/acl-*.json5; do
  dst="$OUT/$(basename "$f")"
  sed "${args[@]}" "$f" >"$dst"
  chmod 600 "$dst"
  if grep -q '@[a-z]*_password@' "$dst"; then
    echo "make_credentials: $dst still has a placeholder (unknown user?)" >&2
    exit 1
  fi
done
echo "make_credentials: rendered $(ls "$HERE"/zenoh/auth-*.json5 "$HERE"/zenoh/acl-*.json5 | wc -l) files into $OUT"
