"""The openvln live dashboard: subscribes to and queries an openvln stack over Zenoh (never
publishes) and draws it with viser. `openvln-dashboard --help` tells how to start it."""

__version__ = "0.1.0"
