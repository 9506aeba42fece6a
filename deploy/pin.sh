#!/usr/bin/env bash
# Run a command pinned to CPU cores, optionally SCHED_FIFO, with a clear warning for every
# setting the system does not permit (the command still runs, without that setting).
#
#   deploy/pin.sh [--core LIST] [--fifo PRIORITY] [--] COMMAND [ARGS...]
#
#   --core LIST      CPUs for `taskset -c`, e.g. 1 or 2,3 or 0-1
#   --fifo PRIORITY  SCHED_FIFO 1..99 via `chrt -f -R`: the command's main thread is FIFO; with
#                    -R (reset-on-fork) threads it starts later stay SCHED_OTHER, so Zenoh's
#                    threads cannot starve the loop's core. Needs root, CAP_SYS_NICE or
#                    RLIMIT_RTPRIO >= PRIORITY (systemd LimitRTPRIO=, `ulimit -r`).
#
# Examples (one host, two cores: vision on core 0, motion on core 1 at FIFO 80):
#   deploy/pin.sh --core 0 -- stepstone vision --course stepping-stones ...
#   deploy/pin.sh --core 1 --fifo 80 -- stepstone motion --course stepping-stones ...
#
# The command replaces this script (exec): signals and the exit code are the command's own.
set -euo pipefail

usage() { sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
warn() { echo "pin.sh: WARNING: $*" >&2; }

CORE=""
FIFO=""
while [ $# -gt 0 ]; do
  case "$1" in
    --core) [ $# -ge 2 ] || usage; CORE=$2; shift 2 ;;
    --core=*) CORE=${1#*=}; shift ;;
    --fifo) [ $# -ge 2 ] || usage; FIFO=$2; shift 2 ;;
    --fifo=*) FIFO=${1#*=}; shift ;;
    -h | --help) usage ;;
    --) shift; break ;;
    -*) echo "pin.sh: unknown option $1" >&2; usage ;;
    *) break ;;
  esac
done
[ $# -ge 1 ] || usage

if [ -n "$CORE" ] && ! [[ "$CORE" =~ ^[0-9]+(-[0-9]+)?(,[0-9]+(-[0-9]+)?)*$ ]]; then
  echo "pin.sh: --core '$CORE': expected a CPU list like 1, 2,3 or 0-1" >&2
  exit 2
fi
if [ -n "$FIFO" ] && { ! [[ "$FIFO" =~ ^[0-9]+$ ]] || [ "$FIFO" -lt 1 ] || [ "$FIFO" -gt 99 ]; }; then
  echo "pin.sh: --fifo '$FIFO': expected a priority 1..99" >&2
  exit 2
fi

PREFIX=()
if [ -n "$CORE" ]; then
  if ! command -v taskset >/dev/null; then
    warn "taskset (util-linux) not installed: running unpinned"
  elif ! taskset -c "$CORE" true 2>/dev/null; then
    warn "cannot pin to CPUs $CORE (allowed here: $(taskset -cp $$ 2>/dev/null | sed 's/.*: //')): running unpinned"
  else
    PREFIX+=(taskset -c "$CORE")
  fi
fi
if [ -n "$FIFO" ]; then
  if ! command -v chrt >/dev/null; then
    warn "chrt (util-linux) not installed: running SCHED_OTHER"
  elif ! chrt -f -R "$FIFO" true 2>/dev/null; then
    warn "SCHED_FIFO priority $FIFO not permitted (need root, CAP_SYS_NICE or RLIMIT_RTPRIO >= $FIFO; rlimit here: $(ulimit -r)): running SCHED_OTHER"
  else
    PREFIX+=(chrt -f -R "$FIFO")
  fi
fi
exec "${PREFIX[@]}" "$@"
