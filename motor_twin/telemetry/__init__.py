"""Recorder, metrics, Rerun streaming, blueprint and reading recordings back."""

import os

# Rerun's Rust side logs connection trouble on stderr, several lines per failure; our own
# one-line warnings say what matters. Set here, before any module imports rerun (its Rust
# logger reads RUST_LOG once). RUST_LOG=warn, set by the user, brings them back.
os.environ.setdefault("RUST_LOG", "off")
