"""replay: records every message to MCAP, plays it back and re-runs a recording bit-for-bit (not built yet)."""
