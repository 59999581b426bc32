#!/usr/bin/env bash
# Stage warp-lang for a device machine in TWO parts instead of the wheel's three: the installed
# tree (from the parts of ../shared/wheel/prepare.sh in .wc/) repacked as tar.xz is ~101 MB, so
# two halves of ~50.5 MB each fit one call's 64 MiB carry with the checkout. Writes .wc2/a and
# .wc2/b (git-ignored via .git/info/exclude). Takes ~3 min of CPU here (xz -9e).
# On the device, back to back:
#   call 1, carry [".wc2/a"]:  mkdir -p /tmp/w && cp -r .wc2/a/* /tmp/w/
#   call 2, carry [".wc2/b"]:  bash .wc2/b/install.sh && export PYTHONPATH=/tmp/site:$PWD && ...
set -euo pipefail
root=$(git rev-parse --show-toplevel)
cd "$root"
[[ -f .wc/c/NAME ]] || bash ../shared/wheel/prepare.sh
grep -qx '/.wc2/' .git/info/exclude 2>/dev/null || echo '/.wc2/' >> .git/info/exclude
tmp=$(mktemp -d)
name=$(cat .wc/c/NAME)
cat .wc/a/part.00 .wc/b/part.01 .wc/c/part.02 > "$tmp/$name"
echo "$(cat .wc/c/SHA256)  $tmp/$name" | sha256sum -c -
python3 -m pip install -q --no-index --no-deps --no-compile --target "$tmp/site" "$tmp/$name"
(cd "$tmp/site" && tar cf - warp warp_lang-*.dist-info) | xz -T2 -9e > "$tmp/site.tar.xz"
rm -rf .wc2 && mkdir -p .wc2/a .wc2/b
split -n 2 -d "$tmp/site.tar.xz" "$tmp/part."
mv "$tmp/part.00" .wc2/a/ && mv "$tmp/part.01" .wc2/b/
# the tests' and benchmarks' extras the device lacks (pyamg for the AMG tests and the pressure step, meshio and
# rich for the ParaView test), ~4 MB: benchmarks/gpu_fluids.sh installs them into /tmp/site from /tmp/w/wheels
python3 -m pip download -q -d .wc2/a/wheels --no-deps --only-binary=:all: --python-version 3.12 \
    --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform any \
    pyamg meshio rich markdown-it-py mdurl pygments || echo "wheels not downloaded: the AMG and ParaView tests stay off"
sha256sum "$tmp/site.tar.xz" | cut -d' ' -f1 > .wc2/b/SHA256
cat > .wc2/b/install.sh <<'SH'
#!/usr/bin/env bash
# Part a in /tmp/w, part b here: join, check, unpack the installed warp-lang tree into /tmp/site.
set -euo pipefail
cat /tmp/w/part.00 .wc2/b/part.01 > /tmp/wsite.tar.xz
echo "$(cat .wc2/b/SHA256)  /tmp/wsite.tar.xz" | sha256sum -c -
mkdir -p /tmp/site
python3 -c "import tarfile; tarfile.open('/tmp/wsite.tar.xz').extractall('/tmp/site')"
PYTHONPATH=/tmp/site python3 -c "import warp as wp; wp.init(); print('warp', wp.__version__, [str(d) for d in wp.get_devices()])"
SH
rm -rf "$tmp"
du -sb .wc2/*
