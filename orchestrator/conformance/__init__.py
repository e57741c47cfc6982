"""The conformance suite of a robot driver (docs/robot-driver.md): the scripted player that plays
the services' side of pick & place against the driver and records what it hears (`player`), the
checks as pure functions of that recording (`checks`), and the runs, in this process or over
Zenoh (`harness`)."""
