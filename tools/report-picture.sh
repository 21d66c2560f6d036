#!/bin/sh
# The pictures of the calibration report in docs/OPERATOR.md: the report of the fixtures rendered by
# headless Chromium, cut into the top of the page and the figures.
# Needs: chromium and imagemagick (Debian: apt-get install -y chromium imagemagick), and a
# release build (cargo build --release).
set -eu
repo=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# From the checkout, so the batch takes its fixtures and the report names them as a user sees them.
(cd "$repo" && target/release/gradcal --batch --out "$work/c.json" --report "$work/report.html" >/dev/null)
cd "$work"
chromium --headless --no-sandbox --disable-gpu --disable-background-networking \
    --disable-component-update --disable-sync --no-first-run --user-data-dir="$work/profile" \
    --window-size=1200,9000 --screenshot="$work/page.png" "file://$work/report.html" 2>/dev/null
# The top (summary, Table I, held-out residuals), and the start of Fig. 3.
convert page.png -crop 1200x1300+0+0 +repage -resize 75% "$repo/docs/report.png"
convert page.png -crop 1200x800+0+1405 +repage -resize 75% "$repo/docs/report-fig3.png"
ls -l "$repo/docs/report.png" "$repo/docs/report-fig3.png"
