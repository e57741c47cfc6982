"""The conformance suite of a robot driver (docs/robot-driver.md): scripted services play the
pick & place task against the driver and check what it sends (`harness`: the scripted player, the
checks of a recording and the runs in this process or over Zenoh)."""
