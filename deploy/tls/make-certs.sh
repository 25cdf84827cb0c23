#!/usr/bin/env bash
# Credentials for an archipel deployment over zenoh TLS: a CA, a router certificate, one
# client certificate and one password per client, and the zenoh configs that use them.
#
#   deploy/tls/make-certs.sh [--san SAN]... [--router NAME]... OUTDIR [CLIENT...]
#
#   --san SAN     a subjectAltName of every router certificate (repeatable), e.g.
#                 --san DNS:head.cluster --san IP:10.0.0.1; default DNS:localhost, IP:127.0.0.1
#   --router NAME a router certificate (CN NAME, both server and client use, so routers can
#                 mesh over mutual TLS); default one named "router"
#   CLIENT        a client certificate and password (CN and user name CLIENT); default:
#                 coordinator ctl island-0 island-1. Islands are "island-<id>", so that
#                 deploy/acl/make-acl.py can give island <id> its own keys.
#
# Writes into OUTDIR (created, mode 700): ca.pem (and ca.key: keep it off the cluster),
# NAME.pem + NAME.key per router and client, passwords.txt (the routers' user:password
# dictionary; routers log in to each other too), and, from the templates next to this
# script, these zenoh configs naming those files by OUTDIR's absolute path:
#   ROUTER-usrpwd.json5  router: TLS, clients prove a user name and password
#   ROUTER-mtls.json5    router: mutual TLS, clients prove a certificate
#   CLIENT-usrpwd.json5  a client of ROUTER-usrpwd (checks the router against ca.pem)
#   CLIENT-mtls.json5    a client of ROUTER-mtls (presents CLIENT.pem)
# An existing CA in OUTDIR is reused (to add clients later); the files of the names given
# (certificates, passwords, configs) are made anew.
# Nothing here is ever committed: keep OUTDIR out of the repository.
set -euo pipefail

usage() {
    sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//' >&2
    exit "${1:-2}"
}

sans=()
routers=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --san) [[ $# -ge 2 ]] || usage; sans+=("$2"); shift 2 ;;
        --router) [[ $# -ge 2 ]] || usage; routers+=("$2"); shift 2 ;;
        -h | --help) usage 0 ;;
        --) shift; break ;;
        -*) echo "make-certs.sh: unknown option $1" >&2; usage ;;
        *) break ;;
    esac
done
[[ $# -ge 1 ]] || usage
out=$1
shift
clients=("$@")
[[ ${#clients[@]} -gt 0 ]] || clients=(coordinator ctl island-0 island-1)
[[ ${#routers[@]} -gt 0 ]] || routers=(router)
[[ ${#sans[@]} -gt 0 ]] || sans=(DNS:localhost IP:127.0.0.1)
command -v openssl >/dev/null || { echo "make-certs.sh: openssl is not installed" >&2; exit 1; }
for n in "${routers[@]}" "${clients[@]}"; do
    [[ $n =~ ^[A-Za-z0-9_.-]+$ && $n != ca ]] || { echo "make-certs.sh: bad name '$n'" >&2; exit 2; }
done
dup=$(printf '%s\n' "${routers[@]}" "${clients[@]}" | sort | uniq -d)
[[ -z $dup ]] || { echo "make-certs.sh: name given twice: $dup" >&2; exit 2; }

here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
chmod 700 "$out"
out=$(cd "$out" && pwd)
umask 077
days=${CERT_DAYS:-825}

newkey() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

if [[ ! -s $out/ca.pem || ! -s $out/ca.key ]]; then
    newkey "$out/ca.key"
    openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$days" -subj "/CN=archipel CA" \
        -addext "basicConstraints=critical,CA:TRUE" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out "$out/ca.pem"
fi

# sign NAME EXTENSIONS: NAME.key (new) and NAME.pem, CN=NAME, signed by the CA
sign() {
    local name=$1 ext=$2
    newkey "$out/$name.key"
    openssl req -new -key "$out/$name.key" -subj "/CN=$name" -out "$out/$name.csr"
    printf '%b\n' "$ext" >"$out/$name.ext"
    openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
        -CAcreateserial -days "$days" -sha256 -extfile "$out/$name.ext" \
        -out "$out/$name.pem" 2>/dev/null
    rm -f "$out/$name.csr" "$out/$name.ext"
}

leaf="basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature,keyEncipherment"
san=$(IFS=,; echo "${sans[*]}")
for r in "${routers[@]}"; do
    sign "$r" "$leaf\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=DNS:$r,$san"
done
for c in "${clients[@]}"; do
    sign "$c" "$leaf\nextendedKeyUsage=clientAuth"
done
rm -f "$out/ca.srl"

# one random password per router and client; the dictionary keeps earlier names' lines
touch "$out/passwords.txt"
for c in "${routers[@]}" "${clients[@]}"; do
    pw=$(openssl rand -hex 16)
    grep -v "^$c:" "$out/passwords.txt" >"$out/passwords.new" || true
    echo "$c:$pw" >>"$out/passwords.new"
    mv "$out/passwords.new" "$out/passwords.txt"
done

# render NAME TEMPLATE OUTFILE: @DIR@, @NAME@ and @PASSWORD@ filled in
render() {
    local name=$1 pw
    pw=$(grep "^$name:" "$out/passwords.txt" | cut -d: -f2-)
    sed -e "s|@DIR@|$out|g" -e "s|@NAME@|$name|g" -e "s|@PASSWORD@|$pw|g" "$2" >"$3"
}
for r in "${routers[@]}"; do
    render "$r" "$here/router-usrpwd.json5.in" "$out/$r-usrpwd.json5"
    render "$r" "$here/router-mtls.json5.in" "$out/$r-mtls.json5"
done
for c in "${clients[@]}"; do
    render "$c" "$here/client-usrpwd.json5.in" "$out/$c-usrpwd.json5"
    render "$c" "$here/client-mtls.json5.in" "$out/$c-mtls.json5"
done
chmod 644 "$out"/*.pem
echo "make-certs.sh: wrote CA, ${#routers[@]} router(s), ${#clients[@]} client(s) to $out" >&2
