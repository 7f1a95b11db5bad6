#!/usr/bin/env bash
# Installs forearm_push with its test tools from this checkout, then runs every check:
# rustfmt, clippy, the Rust tests, ruff, and pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install --quiet --upgrade pip
python3 -m pip install --quiet ".[test]"
cargo fmt --all --check
cargo clippy --workspace --all-targets --release -- -D warnings
cargo test --release -p forearm-push-core
ruff check python tests agents docs/examples
ruff format --check python tests agents docs/examples
python3 -m pytest -q
