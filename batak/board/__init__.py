"""The six-target board: wire protocol, host client, transports and a virtual board.

See PROTOCOL.md beside this file for the wire format.
"""
