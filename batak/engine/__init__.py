"""The protocol engine: protocols as data, counterbalancing, and the session state machine."""
