#!/usr/bin/env bash
# Runs a command in a private network namespace that has only the loopback interface, so
# no DDS packet (ours or a test peer's) can leave this machine. Multicast is enabled on lo
# because DDS discovery uses it where it can. Falls back to running the command directly,
# with a note, where namespaces are not allowed (an unprivileged user): our DDS defaults to
# localhost only and the Cyclone test peer is configured for loopback, so tests stay on lo.
set -euo pipefail
if unshare --net true 2>/dev/null; then
  exec unshare --net bash -c '
    ip link set lo up
    ip link set lo multicast on
    ip route add 224.0.0.0/4 dev lo 2>/dev/null || true
    exec "$@"' bash "$@"
else
  echo "note: cannot create a network namespace here; running on the host's loopback" >&2
  exec "$@"
fi
