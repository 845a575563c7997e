#!/usr/bin/env bash
# make-rig-certs.sh — make the TLS identities and usrpwd credentials of one rig.
#
# Usage: make-rig-certs.sh RIG_ID OUTDIR [EXTRA_SAN ...]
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
    echo "usage: $0 RIG_ID OUTDIR [EXTRA_SAN ...]   (EXTRA_SAN like DNS:host or IP:10.0.0.5)" >&2
    exit 2
}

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

if [[ ! -f $outdir/ca.pem ]]; then
    new_key "$outdir/ca.key"
    cat >"$work/ca.cnf" <<EOF
[req]
distinguished_name = dn
prompt = no
x509_extensions = v3_ca
[dn]
CN = rigbus ${rig_id} CA
O = rigbus
[v3_ca]
basicConstraints = critical, CA:TRUE, pathlen:0
keyUsage = critical, keyCertSign, cRLSign
subjectKeyIdentifier = hash
EOF
    "$OPENSSL" req -new -x509 -sha256 -days "$DAYS_CA" -key "$outdir/ca.key" \
        -config "$work/ca.cnf" -out "$outdir/ca.pem"
    echo "made rig CA $outdir/ca.pem" >&2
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
CN = ${id}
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
            -CA "$outdir/ca.pem" -CAkey "$outdir/ca.key" -CAcreateserial -CAserial "$work/ca.srl" \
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

# Certificates are public; keys and passwords stay 600.
chmod 644 "$outdir"/*.pem
chmod 600 "$outdir"/*.key "$outdir"/*.password "$outdir/usrpwd.txt"
for id in "${IDENTITIES[@]}"; do
    "$OPENSSL" verify -CAfile "$outdir/ca.pem" "$outdir/$id.pem" >/dev/null
done
echo "rig $rig_id identities in $outdir: ${IDENTITIES[*]}" >&2
