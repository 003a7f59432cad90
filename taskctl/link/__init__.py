"""The wire: message schemas, Zenoh sessions and keys (the only package that imports zenoh)."""
