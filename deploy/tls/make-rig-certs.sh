#!/usr/bin/env bash
# make-rig-certs.sh — make the TLS identities and usrpwd credentials of one rig.
#
# Usage: make-rig-certs.sh [--ca-dir FLEET_CA_DIR] [--identities "ID ..."] [--extra-user NAME=FILE]
#                          RIG_ID OUTDIR [EXTRA_SAN ...]
#
# Fleet mode (--ca-dir; deploy/tls/make-fleet-certs.sh drives it): the leaves are signed by the
# fleet CA in FLEET_CA_DIR (ca.pem, ca.key; made there if missing) instead of a CA of this rig,
# OUTDIR gets a copy of its ca.pem, and each leaf's CN is "<id>.<RIG_ID>" (e.g.
# controller.rig2), so one rig's certificate never matches another rig's ACL subject.
# --identities replaces the default identity list; --extra-user NAME=FILE (repeatable) adds
# "NAME:<password in FILE>" to usrpwd.txt (the fleet's control identity on every rig router).
#
# Writes into OUTDIR (created with mode 700):
#   ca.pem, ca.key                 the rig CA (self-signed, 10 years); keep ca.key offline
#   <id>.pem, <id>.key             for id in router gateway controller operator telemetry:
#                                  leaf cert signed by the rig CA, CN = <id> (the identity the
#                                  router's access control matches in cert_common_names)
#   <id>.password                  random usrpwd password of <id> (one line, no newline)
#   usrpwd.txt                     the router's dictionary_file: "<id>:<password>" per line
#
# Every leaf carries SAN DNS:localhost, IP:127.0.0.1 and DNS:<id>, plus EXTRA_SAN entries
# (e.g. DNS:rig-edge.local IP:10.0.0.5) so clients on other hosts can verify the router's name.
# Existing files are kept (re-running adds what is missing), so rotating one identity means
# deleting its files and re-running. Needs openssl (>= 1.1.1).
set -euo pipefail

IDENTITIES=(router gateway controller operator telemetry)
DAYS_CA=3650
DAYS_LEAF=825

usage() {
    echo "usage: $0 [--ca-dir DIR] [--identities \"ID ...\"] [--extra-user NAME=FILE] RIG_ID OUTDIR [EXTRA_SAN ...]" \
         "  (EXTRA_SAN like DNS:host or IP:10.0.0.5)" >&2
    exit 2
}

ca_dir=""
extra_users=()
while [[ $# -gt 0 && $1 == --* ]]; do
    case $1 in
        --ca-dir) [[ $# -ge 2 ]] || usage; ca_dir=$2; shift 2 ;;
        --identities) [[ $# -ge 2 ]] || usage; read -r -a IDENTITIES <<<"$2"; shift 2 ;;
        --extra-user) [[ $# -ge 2 ]] || usage; extra_users+=("$2"); shift 2 ;;
        *) echo "error: unknown option $1" >&2; usage ;;
    esac
done
for id in "${IDENTITIES[@]}"; do
    if [[ ! $id =~ ^[a-z][a-z0-9_-]{0,31}$ ]]; then
        echo "error: identity '$id' must be 1-32 characters of [a-z0-9_-]" >&2
        exit 2
    fi
done
for entry in "${extra_users[@]}"; do
    if [[ ! ${entry%%=*} =~ ^[a-z][a-z0-9_-]{0,31}$ || $entry != *=* || ! -f ${entry#*=} ]]; then
        echo "error: --extra-user '$entry' must be NAME=FILE with an existing password FILE" >&2
        exit 2
    fi
done

[[ $# -ge 2 ]] || usage
rig_id=$1
outdir=$2
shift 2
extra_sans=("$@")

# Same rule as gateway/contract/keys.py validate_rig_id: one safe key chunk.
if [[ ! $rig_id =~ ^[A-Za-z0-9_-]{1,64}$ ]]; then
    echo "error: rig id '$rig_id' must be 1-64 characters of [A-Za-z0-9_-]" >&2
    exit 2
fi
for san in "${extra_sans[@]}"; do
    if [[ ! $san =~ ^(DNS|IP):[A-Za-z0-9.:_-]+$ ]]; then
        echo "error: extra SAN '$san' must look like DNS:name or IP:address" >&2
        exit 2
    fi
done

OPENSSL=${OPENSSL:-openssl}
umask 077
mkdir -p "$outdir"
chmod 700 "$outdir"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

new_key() {
    # PKCS#8 EC P-256: accepted by rustls (zenoh's TLS) and small.
    "$OPENSSL" genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null
}

# The CA that signs the leaves: this rig's own (OUTDIR), or the fleet's (--ca-dir).
if [[ -n $ca_dir ]]; then
    mkdir -p "$ca_dir"
    chmod 700 "$ca_dir"
    ca_home=$ca_dir
    ca_name="rigbus fleet CA"
    cn_suffix=".${rig_id}"
else
    ca_home=$outdir
    ca_name="rigbus ${rig_id} CA"
    cn_suffix=""
fi

if [[ ! -f $ca_home/ca.pem ]]; then
    new_key "$ca_home/ca.key"
    cat >"$work/ca.cnf" <<EOF
[req]
distinguished_name = dn
prompt = no
x509_extensions = v3_ca
[dn]
CN = ${ca_name}
O = rigbus
[v3_ca]
basicConstraints = critical, CA:TRUE, pathlen:0
keyUsage = critical, keyCertSign, cRLSign
subjectKeyIdentifier = hash
EOF
    "$OPENSSL" req -new -x509 -sha256 -days "$DAYS_CA" -key "$ca_home/ca.key" \
        -config "$work/ca.cnf" -out "$ca_home/ca.pem"
    chmod 644 "$ca_home/ca.pem"
    echo "made $ca_name $ca_home/ca.pem" >&2
fi
if [[ -n $ca_dir ]]; then
    cp "$ca_dir/ca.pem" "$outdir/ca.pem"  # what this rig's routers and clients trust
fi

sans="DNS:localhost,IP:127.0.0.1"
for san in "${extra_sans[@]}"; do
    sans="$sans,$san"
done

for id in "${IDENTITIES[@]}"; do
    if [[ ! -f $outdir/$id.pem ]]; then
        new_key "$outdir/$id.key"
        cat >"$work/$id.cnf" <<EOF
[req]
distinguished_name = dn
prompt = no
[dn]
CN = ${id}${cn_suffix}
O = rigbus ${rig_id}
[v3_leaf]
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature, keyAgreement
extendedKeyUsage = serverAuth, clientAuth
subjectAltName = DNS:${id},${sans}
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid
EOF
        "$OPENSSL" req -new -sha256 -key "$outdir/$id.key" -config "$work/$id.cnf" -out "$work/$id.csr"
        "$OPENSSL" x509 -req -sha256 -days "$DAYS_LEAF" -in "$work/$id.csr" \
            -CA "$ca_home/ca.pem" -CAkey "$ca_home/ca.key" -CAcreateserial -CAserial "$work/ca.srl" \
            -extfile "$work/$id.cnf" -extensions v3_leaf -out "$outdir/$id.pem" 2>/dev/null
        echo "made $id certificate $outdir/$id.pem" >&2
    fi
    if [[ ! -f $outdir/$id.password ]]; then
        # 24 random bytes, base64 without '/', '+', '=' (the dictionary file splits on ':').
        "$OPENSSL" rand -base64 24 | tr -d '/+=\n' >"$outdir/$id.password"
    fi
done

# The router's usrpwd dictionary is always rebuilt from the password files.
: >"$outdir/usrpwd.txt"
for id in "${IDENTITIES[@]}"; do
    printf '%s:%s\n' "$id" "$(cat "$outdir/$id.password")" >>"$outdir/usrpwd.txt"
done
for entry in "${extra_users[@]}"; do
    printf '%s:%s\n' "${entry%%=*}" "$(tr -d '\n' <"${entry#*=}")" >>"$outdir/usrpwd.txt"
done

# Certificates are public; keys and passwords stay 600.
chmod 644 "$outdir"/*.pem
chmod 600 "$outdir"/*.key "$outdir"/*.password "$outdir/usrpwd.txt"
for id in "${IDENTITIES[@]}"; do
    "$OPENSSL" verify -CAfile "$outdir/ca.pem" "$outdir/$id.pem" >/dev/null
done
echo "rig $rig_id identities in $outdir: ${IDENTITIES[*]}" >&2
