#!/usr/bin/env bash
# Runs a command where LCM's UDP multicast works and stays on this machine: in a private
# network namespace with multicast routed to lo when one can be made (root, or an unprivileged
# user namespace), else directly with ttl=0 (liblcm's default keeps packets on this host).
set -euo pipefail
[ "$#" -gt 0 ] || { echo "usage: $0 COMMAND [ARGS...]" >&2; exit 2; }
setup='ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo'
if [ "$(id -u)" -eq 0 ]; then flags=(--net); else flags=(--net --map-root-user); fi
if unshare "${flags[@]}" sh -c "$setup" >/dev/null 2>&1; then
  echo "multicast: running in a private network namespace (multicast on lo)" >&2
  exec unshare "${flags[@]}" -- sh -c "$setup && exec \"\$0\" \"\$@\"" "$@"
fi
echo "multicast: no private network namespace here; using ttl=0 on this host's interfaces" >&2
export LCM_DEFAULT_URL="${LCM_DEFAULT_URL:-udpm://239.255.76.67:7667?ttl=0}"
exec "$@"
