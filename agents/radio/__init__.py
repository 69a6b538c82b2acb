"""agents.radio: the serial radio link to a real robot — the binary frame, the bridge, the firmware emulator.

`frame` owns the bytes on the serial line (docs/bridge.md lays them out byte by byte) and the
checks a receiver makes; `bridge` is `shoal bridge` (fish/I/action in, frames out, the robot's
replies back as fish/I/telemetry); `firmware` is `shoal firmware`, a robot's firmware emulated
on a pseudo-terminal (it runs Eq. (1)'s CPG from `simhub.cpg`). numpy, zenoh and pyserial; no torch.
"""
