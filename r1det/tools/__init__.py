"""Command-line tools mirroring YARP's (name list, read, write, rpc, connect, ping)."""
