"""The Zenoh bus: session, key space, every message type, the tick encoder, the CLI's bus client."""
