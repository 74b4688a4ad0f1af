#!/usr/bin/env bash
# Generates the throw-away certificates the TLS tests use (tests/tests/hostile_peer.rs, module
# `secure`), into the directory given as the only argument. Nothing generated is committed: the
# tests run this script into a temporary directory each time.
#
#   ca.pem / ca.key           a test certificate authority
#   server.pem / server.key   policy_node's certificate, for 127.0.0.1 and localhost, signed by ca
#   client.pem / client.key   a client certificate (CN sim_node), signed by ca (mutual TLS)
#   rogue-ca.pem              another authority nobody trusts
#   rogue.pem / rogue.key     a client certificate signed by rogue-ca
#
# Keys are ECDSA P-256; certificates are valid for one day. Needs the openssl command.
set -euo pipefail
out=${1:?usage: make-test-certs.sh OUTPUT_DIR}
mkdir -p "$out"
cd "$out"
key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

ca() { # name subject
  key "$1.key"
  openssl req -x509 -new -key "$1.key" -subj "/CN=$2" -days 1 -sha256 \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$1.pem" 2>/dev/null
}

leaf() { # name subject ca extensions
  key "$1.key"
  openssl req -new -key "$1.key" -subj "/CN=$2" -out "$1.csr" 2>/dev/null
  printf '%s\n' "basicConstraints=critical,CA:FALSE" "$4" >"$1.ext"
  openssl x509 -req -in "$1.csr" -CA "$3.pem" -CAkey "$3.key" -CAcreateserial -days 1 -sha256 \
    -extfile "$1.ext" -out "$1.pem" 2>/dev/null
  rm -f "$1.csr" "$1.ext"
}

ca ca "policy_node test CA"
ca rogue-ca "rogue test CA"
leaf server policy_node ca "subjectAltName=IP:127.0.0.1,DNS:localhost
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth"
leaf client sim_node ca "keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth"
leaf rogue sim_node rogue-ca "keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth"
rm -f ./*.srl
