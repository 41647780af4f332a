#!/usr/bin/env bash
# System libraries the Python wheels need but do not ship (open3d links libusb-1.0).
# Installs them with apt-get when missing and we are allowed to; otherwise says what to install.
set -eu
missing=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || missing+=(libusb-1.0-0)
ldconfig -p 2>/dev/null | grep -q 'libgomp.so.1' || missing+=(libgomp1)
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "sysdeps: installing ${missing[*]}"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
else
    echo "sysdeps: please install the system packages: ${missing[*]} (open3d needs them)" >&2
    exit 1
fi
