#!/usr/bin/env bash
# install.sh — install rigbus on a rig edge computer (systemd, SocketCAN).
#
# Usage: deploy/install.sh --rig-id ID [--can-interface IFACE] [--destdir DIR]
#                          [--san DNS:host|IP:addr ...] [--router-connect ENDPOINT]
#                          [--no-python] [--no-systemctl]
#
# Needs: bash, openssl (the rig's certificates), python3 >= 3.11 with its venv module (Debian/
# Ubuntu: apt-get install python3-venv openssl) and a reachable Python package index (PyPI or a
# local mirror: pip installs rigbus and its dependencies into /opt/rigbus/venv). It checks each
# before changing anything.
#
#   /opt/rigbus/venv        Python venv with rigbus installed from this checkout (--no-python skips)
#   /opt/rigbus/deploy/can  CAN setup scripts used by rigbus-can@.service
#   /opt/rigbus/docs        docs/deploy.md
#   /etc/rigbus/            *.env, gateway.toml, controller.toml (kept if they exist)
#   /etc/rigbus/tls/        rig CA, identities, usrpwd dictionary (make-rig-certs.sh)
#   /etc/rigbus/zenoh/      secure Zenoh configs rendered for this rig (render_configs.py)
#   /etc/systemd/system/    rigbus-router, rigbus-gateway, rigbus-controller, rigbus-can@, rigbus.target
#   /etc/udev/rules.d/90-rigbus-can.rules  starts rigbus-can@<iface> when the CAN interface appears
#   /etc/sysusers.d/rigbus.conf  the rigbus user
#
# --destdir stages everything under DIR (no user creation, no chown, no systemctl): for
# packaging and for the tests. Run as root otherwise. Re-running keeps existing secrets and
# configs (delete a file to regenerate it).
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(dirname "$here")
rig_id=""
destdir=""
sans=()
router_connect="tls/localhost:7447"
can_interface="can0"
python=1
systemctl_ok=1
while [[ $# -gt 0 ]]; do
    case $1 in
        --rig-id) rig_id=$2; shift 2 ;;
        --can-interface) can_interface=$2; shift 2 ;;
        --destdir) destdir=$2; shift 2 ;;
        --san) sans+=("$2"); shift 2 ;;
        --router-connect) router_connect=$2; shift 2 ;;
        --no-python) python=0; shift ;;
        --no-systemctl) systemctl_ok=0; shift ;;
        -h|--help) sed -n '2,25p' "$0"; exit 0 ;;
        *) echo "error: unknown argument $1" >&2; exit 2 ;;
    esac
done
[[ -n $rig_id ]] || { echo "error: --rig-id is required" >&2; exit 2; }
if [[ ! $rig_id =~ ^[A-Za-z0-9_-]{1,64}$ ]]; then
    echo "error: rig id '$rig_id' must be 1-64 characters of [A-Za-z0-9_-]" >&2
    exit 2
fi
if [[ -z $destdir && $(id -u) -ne 0 ]]; then
    echo "error: run as root, or stage with --destdir DIR" >&2
    exit 2
fi
if [[ ! $can_interface =~ ^[A-Za-z0-9_.-]{1,15}$ ]]; then
    echo "error: CAN interface name '$can_interface' is not a valid Linux interface name" >&2
    exit 2
fi
root=${destdir%/}
PY=${PYTHON:-python3}

# --- what this needs, checked before anything is written ----------------------------------------
command -v openssl >/dev/null || { echo "error: openssl is not installed (apt-get install openssl)" >&2; exit 2; }
command -v "$PY" >/dev/null || { echo "error: $PY not found (install Python >= 3.11)" >&2; exit 2; }
"$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
    || { echo "error: $PY is older than Python 3.11" >&2; exit 2; }
if (( python )); then
    "$PY" -c 'import ensurepip, venv' 2>/dev/null \
        || { echo "error: $PY has no venv/ensurepip module (apt-get install python3-venv)" >&2; exit 2; }
    # pip reads the index from pip.conf / PIP_INDEX_URL; ask it for one package to be sure it answers.
    "$PY" -m pip download --no-deps --quiet --dest "$(mktemp -d)" msgpack >/dev/null 2>&1 \
        || { echo "error: no Python package index reachable (set PIP_INDEX_URL to a mirror, or use --no-python)" >&2; exit 2; }
fi

install -d -m 755 "$root/opt/rigbus/deploy/can" "$root/opt/rigbus/docs" "$root/etc/rigbus" \
    "$root/etc/systemd/system" "$root/etc/sysusers.d" "$root/etc/udev/rules.d"
install -d -m 750 "$root/etc/rigbus/zenoh"

install -m 755 "$here/can/setup-can.sh" "$here/can/setup-vcan.sh" "$root/opt/rigbus/deploy/can/"
install -m 644 "$here/can/80-rigbus-can0.network" "$here/can/80-rigbus-can0.link" "$root/opt/rigbus/deploy/can/"
if [[ -f $repo/docs/deploy.md ]]; then
    install -m 644 "$repo/docs/deploy.md" "$root/opt/rigbus/docs/"
fi
for unit in rigbus-router.service rigbus-gateway.service rigbus-controller.service \
            rigbus-can@.service rigbus.target; do
    install -m 644 "$here/systemd/$unit" "$root/etc/systemd/system/"
done
install -m 644 "$here/systemd/rigbus.sysusers.conf" "$root/etc/sysusers.d/rigbus.conf"
install -m 644 "$here/can/90-rigbus-can.rules" "$root/etc/udev/rules.d/90-rigbus-can.rules"

# Site configuration: never overwrite what the operator already edited. New copies of the
# example TOMLs get this rig's id: the router's access control admits only rig/<rig_id>/**.
for f in "$here"/rig/*.env "$here"/rig/*.toml; do
    [[ -e $f ]] || continue
    target="$root/etc/rigbus/$(basename "$f")"
    if [[ ! -e $target ]]; then
        install -m 640 "$f" "$target"
        if [[ $target == *.toml ]]; then
            sed -i -E "s/^rig_id = \"[^\"]*\"/rig_id = \"$rig_id\"/" "$target"
        fi
        if [[ $(basename "$target") == can.env ]]; then
            sed -i -E "s/^CAN_INTERFACE=.*/CAN_INTERFACE=$can_interface/" "$target"
        fi
    fi
done

# Secrets and the secure Zenoh configs of this rig.
bash "$here/tls/make-rig-certs.sh" "$rig_id" "$root/etc/rigbus/tls" "${sans[@]}"
if [[ ! -e $root/etc/rigbus/zenoh/router.json5 ]]; then
    "$PY" "$here/zenoh/render_configs.py" --rig-id "$rig_id" --secrets-dir "$root/etc/rigbus/tls" \
        --runtime-secrets-dir /etc/rigbus/tls --out-dir "$root/etc/rigbus/zenoh" \
        --router-listen tls/0.0.0.0:7447 --router-connect "$router_connect"
fi

if (( python )); then
    "$PY" -m venv "$root/opt/rigbus/venv"
    "$root/opt/rigbus/venv/bin/python" -m pip install --quiet "$repo"
fi

if [[ -z $destdir ]]; then
    systemd-sysusers /etc/sysusers.d/rigbus.conf
    # The services read their secrets as group rigbus; nobody else can.
    chown -R root:rigbus /etc/rigbus
    chmod 750 /etc/rigbus/tls /etc/rigbus/zenoh
    chmod 640 /etc/rigbus/tls/*.key /etc/rigbus/tls/*.password /etc/rigbus/tls/usrpwd.txt \
        /etc/rigbus/zenoh/*.json5
    # The CA key signs identities: root only, and better moved off the rig (docs/deploy.md).
    chown root:root /etc/rigbus/tls/ca.key
    chmod 600 /etc/rigbus/tls/ca.key
    if (( systemctl_ok )); then
        systemctl daemon-reload
        udevadm control --reload 2>/dev/null || true
        echo "installed; start with: systemctl enable --now rigbus.target" >&2
    fi
fi
echo "rigbus installed for rig $rig_id under ${root:-/}" >&2
