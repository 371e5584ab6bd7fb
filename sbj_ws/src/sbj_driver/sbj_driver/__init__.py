"""Hardware driver of the SBJ over CANopen."""
