#!/usr/bin/env bash
# Installs forearm_push with its test tools from this checkout, then runs every check:
# rustfmt, clippy, rustdoc, the Rust tests, ruff, and pytest (gymnasium 1.4, the high end of the
# supported range). Then the whole pytest suite again in a second venv with the [rllib]
# extra: ray 2.60 pins gymnasium 1.2.2, the low end, and the Ray cluster tests run there.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install --quiet --upgrade pip
python3 -m pip install --quiet ".[test]"
cargo fmt --all --check
cargo clippy --workspace --all-targets --release -- -D warnings
# The core's docs: a link to a private or missing item fails.
RUSTDOCFLAGS="-D warnings" cargo doc -p forearm-push-core --no-deps --quiet
cargo test --release -p forearm-push-core
ruff check python tests agents docs/examples
ruff format --check python tests agents docs/examples
python3 -m pytest -q

# --system-site-packages reuses torch, SB3 and the test tools installed above (torch from
# PyPI is about 3 GB: never install it twice); the venv holds ray and gymnasium 1.2.2.
venv=.venv-rllib
python3 -m venv --system-site-packages "$venv"
"$venv/bin/python" -m pip install --quiet ".[rllib]"
"$venv/bin/python" -c "import gymnasium, ray; print('gymnasium', gymnasium.__version__, 'ray', ray.__version__)"
# The RLlib tests fail rather than skip here if ray cannot be imported.
FOREARM_PUSH_REQUIRE_RAY=1 "$venv/bin/python" -m pytest -q
