#!/usr/bin/env bash
# Make a TEST certificate authority and the certificates taskctl's secure Zenoh configs expect.
#
#   deploy/make-certs.sh OUT_DIR [--san DNS:router.lan] [--san IP:192.168.10.2] ...
#
# Writes into OUT_DIR (created if missing; keys are mode 600):
#   ca.crt ca.key                      the test CA (every process trusts ca.crt)
#   router.crt router.key              the router; subjectAltName localhost, 127.0.0.1, ::1 and
#                                      every --san given (the name clients put in their endpoint)
#   controller.crt controller.key      CN=controller   (taskctl serve)
#   robot.crt robot.key                CN=robot        (taskctl robot, the real robot's bridge)
#   client-goal.crt client-goal.key    CN=client-goal  (taskctl goal / status, goal senders)
#   operator.crt operator.key          CN=operator     (the e-stop)
# The common name is the identity the router's access_control matches (cert_common_names in
# deploy/secure/router-secure.json5), so the file name, the CN and the ACL subject agree.
#
# Idempotent: an existing CA is kept; an existing certificate is kept while it verifies against
# the CA, matches its key and (for the router) already carries every requested name; anything
# else is (re)issued. Remove OUT_DIR to start over. Needs only openssl, no network.
#
# This is for tests and trials. In production use your organisation's CA, keep ca.key off the
# robots, and give each machine only its own key (see docs/security.md).
set -euo pipefail

usage() { echo "usage: $0 OUT_DIR [--san DNS:name|IP:addr]..." >&2; exit 2; }
[[ $# -ge 1 ]] || usage
out=$1
shift
extra_sans=()
while [[ $# -gt 0 ]]; do
    case $1 in
        --san) [[ $# -ge 2 ]] || usage; extra_sans+=("$2"); shift 2 ;;
        *) usage ;;
    esac
done

command -v openssl >/dev/null || { echo "$0: openssl not found" >&2; exit 3; }
mkdir -p "$out"
umask 077
CA_DAYS=3650
LEAF_DAYS=825
ROLES=(controller robot client-goal operator)

new_key() {  # PKCS#8 EC P-256 key: rustls (Zenoh's TLS) reads it
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null
    chmod 600 "$1"
}

serial() { echo "0x$(openssl rand -hex 15)"; }  # 120 random bits, positive

key_matches() {  # cert key
    [[ "$(openssl x509 -in "$1" -noout -pubkey)" == "$(openssl pkey -in "$2" -pubout)" ]]
}

# --- the CA ---------------------------------------------------------------------------------
if [[ ! -s "$out/ca.crt" || ! -s "$out/ca.key" ]] || ! key_matches "$out/ca.crt" "$out/ca.key" 2>/dev/null; then
    new_key "$out/ca.key"
    openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$CA_DAYS" -set_serial "$(serial)" \
        -subj "/O=taskctl test/CN=taskctl test CA" \
        -addext "basicConstraints=critical,CA:TRUE,pathlen:0" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -addext "subjectKeyIdentifier=hash" \
        -out "$out/ca.crt"
    chmod 644 "$out/ca.crt"
    echo "made $out/ca.crt"
fi

# --- leaf certificates ----------------------------------------------------------------------
# issue NAME CN EXT_USAGE SAN: sign NAME.crt for CN with the CA, unless a valid one is there.
issue() {
    local name=$1 cn=$2 usage=$3 san=$4 crt="$out/$1.crt" key="$out/$1.key"
    if [[ -s "$crt" && -s "$key" ]] \
        && openssl verify -CAfile "$out/ca.crt" "$crt" >/dev/null 2>&1 \
        && key_matches "$crt" "$key" 2>/dev/null \
        && has_names "$crt" "$san"; then
        return 0
    fi
    new_key "$key"
    local ext
    ext=$(mktemp)
    # shellcheck disable=SC2064
    trap "rm -f '$ext' '$out/$name.csr'" RETURN
    {
        echo "basicConstraints=critical,CA:FALSE"
        echo "keyUsage=critical,digitalSignature,keyEncipherment"
        echo "extendedKeyUsage=$usage"
        echo "subjectKeyIdentifier=hash"
        echo "authorityKeyIdentifier=keyid,issuer"
        echo "subjectAltName=$san"
    } >"$ext"
    openssl req -new -key "$key" -subj "/O=taskctl test/CN=$cn" -out "$out/$name.csr"
    openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.crt" -CAkey "$out/ca.key" \
        -set_serial "$(serial)" -days "$LEAF_DAYS" -sha256 -extfile "$ext" -out "$crt" 2>/dev/null
    chmod 644 "$crt"
    echo "made $crt (CN=$cn)"
}

# has_names CRT "DNS:a,IP:b": the certificate's subjectAltName lists every name asked for.
has_names() {
    local text want
    text=$(openssl x509 -in "$1" -noout -ext subjectAltName 2>/dev/null | tr -d ' ') || return 1
    IFS=',' read -r -a want <<<"$2"
    for n in "${want[@]}"; do
        n=${n/IP:/IPAddress:}
        [[ ",${text//$'\n'/,}," == *",$n,"* ]] || return 1
    done
}

router_san="DNS:localhost,IP:127.0.0.1,IP:0:0:0:0:0:0:0:1"
for s in "${extra_sans[@]+"${extra_sans[@]}"}"; do router_san+=",$s"; done
# The router is also a TLS client when it connects to another router, hence clientAuth too.
issue router router serverAuth,clientAuth "$router_san"
for role in "${ROLES[@]}"; do
    issue "$role" "$role" clientAuth "DNS:$role"
done
