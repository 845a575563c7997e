#!/usr/bin/env bash
# make-fleet-certs.sh — one fleet CA, the control room's identities and every rig's, for a fleet
# of rigs sharing one control-room router (docs/network.md "A secure fleet").
#
# Usage: make-fleet-certs.sh FLEETDIR --control SAN[,SAN...] --rig RIG_ID[=SAN[,SAN...]] [--rig ...]
#
#   --control SANS   names under which the control-room router is reached (DNS:name / IP:addr),
#                    e.g. IP:10.0.9.1,DNS:control.lab
#   --rig ID=SANS    one rig (repeatable): its rig id and the names under which the control
#                    router reaches that rig's router, e.g. rig1=IP:10.0.1.5,DNS:rig1-edge
#
# Writes:
#   FLEETDIR/ca.pem, ca.key        the fleet CA (keep ca.key offline once everything is issued)
#   FLEETDIR/fleet/                the control room: ca.pem, router.{pem,key,password} (CN
#                                  router.fleet, the control-room router), control.{pem,key,password}
#                                  (CN control.fleet: the read-only identity of the control-room
#                                  router's links to the rigs, the recorder and remote readers),
#                                  usrpwd.txt (the control router's dictionary)
#   FLEETDIR/<rig id>/             make-rig-certs.sh --ca-dir FLEETDIR output: ca.pem (fleet CA),
#                                  router gateway controller operator telemetry with CN
#                                  <identity>.<rig id>, and usrpwd.txt holding also "control:<pw>"
#
# Re-running keeps what exists and adds what is missing (e.g. a new --rig). Needs openssl.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)

usage() {
    echo "usage: $0 FLEETDIR --control SAN[,SAN...] --rig RIG_ID[=SAN[,SAN...]] [--rig ...]" >&2
    exit 2
}

[[ $# -ge 1 && $1 != --* ]] || usage
fleetdir=$1
shift
control_sans=""
rigs=()
while [[ $# -gt 0 ]]; do
    case $1 in
        --control) [[ $# -ge 2 ]] || usage; control_sans=$2; shift 2 ;;
        --rig) [[ $# -ge 2 ]] || usage; rigs+=("$2"); shift 2 ;;
        *) echo "error: unknown argument $1" >&2; usage ;;
    esac
done
[[ ${#rigs[@]} -ge 1 ]] || { echo "error: name at least one --rig" >&2; exit 2; }

split_sans() {  # "A,B" -> one SAN per line (empty input: nothing)
    [[ -z $1 ]] || tr ',' '\n' <<<"$1"
}

for rig in "${rigs[@]}"; do
    if [[ ${rig%%=*} == fleet ]]; then
        echo "error: rig id 'fleet' is the control room's" >&2
        exit 2
    fi
done

mapfile -t sans < <(split_sans "$control_sans")
bash "$here/make-rig-certs.sh" --ca-dir "$fleetdir" --identities "router control" \
    fleet "$fleetdir/fleet" "${sans[@]}"
for rig in "${rigs[@]}"; do
    rig_id=${rig%%=*}
    rig_sans=""
    [[ $rig == *=* ]] && rig_sans=${rig#*=}
    mapfile -t sans < <(split_sans "$rig_sans")
    bash "$here/make-rig-certs.sh" --ca-dir "$fleetdir" --extra-user "control=$fleetdir/fleet/control.password" \
        "$rig_id" "$fleetdir/$rig_id" "${sans[@]}"
done
echo "fleet CA $fleetdir/ca.pem; control room in $fleetdir/fleet; rigs: ${rigs[*]%%=*}" >&2
