#!/usr/bin/env bash
# setup-vcan.sh — create a virtual SocketCAN interface (default vcan0) for desk tests with
# kernel CAN: `python -m simrig run -i socketcan -c vcan0` and `python -m gateway run -i socketcan
# -c vcan0` then share it like a real bus (candump vcan0 shows the frames).
#
# Usage: setup-vcan.sh [--dry-run] [--delete] [IFACE]
# Needs root and the vcan kernel module (not available in containers without kernel CAN; use
# python-can-remote there, see docs/deploy.md).
set -euo pipefail

dry_run=0
delete=0
while [[ $# -gt 0 ]]; do
    case $1 in
        --dry-run) dry_run=1; shift ;;
        --delete) delete=1; shift ;;
        -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
        -*) echo "error: unknown option $1" >&2; exit 2 ;;
        *) break ;;
    esac
done
iface=${1:-vcan0}
txqueuelen=${CAN_TXQUEUELEN:-128}
if [[ ! $iface =~ ^[A-Za-z0-9_.-]{1,15}$ ]]; then
    echo "error: interface name '$iface' is not a valid Linux interface name" >&2
    exit 2
fi
if [[ ! $txqueuelen =~ ^[0-9]+$ ]]; then
    echo "error: CAN_TXQUEUELEN=$txqueuelen must be a non-negative integer" >&2
    exit 2
fi

run() {
    if (( dry_run )); then
        echo "$*"
    else
        "$@"
    fi
}

if (( delete )); then
    run ip link delete "$iface" type vcan
    exit 0
fi

run modprobe vcan
if (( dry_run )) || ! ip link show "$iface" >/dev/null 2>&1; then
    run ip link add dev "$iface" type vcan
fi
# vcan has no bitrate; keep the same queue length as the real bus so tests see the same drops.
run ip link set "$iface" txqueuelen "$txqueuelen"
run ip link set "$iface" up
