# The real robot over CANopen (robot.launch.py); see docs/driver.md for what to change.
/sbj/driver:
  ros__parameters:
    can_interface: socketcan
    can_channel: can0
    emulate: false
