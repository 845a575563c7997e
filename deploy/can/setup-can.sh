#!/usr/bin/env bash
# setup-can.sh — configure and bring up a SocketCAN interface for the rig.
#
# Usage: setup-can.sh [--dry-run] [--down] [IFACE]
#   IFACE defaults to can0. Settings from the environment (rigbus-can@.service reads
#   /etc/rigbus/can.env): CAN_BITRATE (1000000), CAN_RESTART_MS (100), CAN_TXQUEUELEN (128).
#   --dry-run prints the ip(8) commands instead of running them (no root needed).
#   --down takes the interface down.
# Needs root (CAP_NET_ADMIN) and iproute2.
set -euo pipefail

dry_run=0
down=0
while [[ $# -gt 0 ]]; do
    case $1 in
        --dry-run) dry_run=1; shift ;;
        --down) down=1; shift ;;
        -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
        -*) echo "error: unknown option $1" >&2; exit 2 ;;
        *) break ;;
    esac
done
iface=${1:-${CAN_INTERFACE:-can0}}
bitrate=${CAN_BITRATE:-1000000}
restart_ms=${CAN_RESTART_MS:-100}
txqueuelen=${CAN_TXQUEUELEN:-128}

if [[ ! $iface =~ ^[A-Za-z0-9_.-]{1,15}$ ]]; then
    echo "error: interface name '$iface' is not a valid Linux interface name" >&2
    exit 2
fi
for pair in "CAN_BITRATE=$bitrate" "CAN_RESTART_MS=$restart_ms" "CAN_TXQUEUELEN=$txqueuelen"; do
    if [[ ! ${pair#*=} =~ ^[0-9]+$ ]]; then
        echo "error: $pair must be a non-negative integer" >&2
        exit 2
    fi
done
if (( bitrate < 10000 || bitrate > 1000000 )); then
    echo "error: CAN_BITRATE=$bitrate outside classic CAN's 10000..1000000 bit/s" >&2
    exit 2
fi

run() {
    if (( dry_run )); then
        echo "$*"
    else
        "$@"
    fi
}

if (( down )); then
    run ip link set "$iface" down
    exit 0
fi

# The bitrate can only be changed while the link is down.
run ip link set "$iface" down
# restart-ms: after bus-off the controller rejoins the bus by itself after this many ms,
# instead of staying silent until someone intervenes (the drives fault on the command timeout
# meanwhile, and the gateway reports the link loss).
run ip link set "$iface" type can bitrate "$bitrate" restart-ms "$restart_ms"
run ip link set "$iface" txqueuelen "$txqueuelen"
run ip link set "$iface" up
if (( ! dry_run )); then
    ip -details -statistics link show "$iface"
fi
