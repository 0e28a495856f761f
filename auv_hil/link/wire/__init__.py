"""MAVLink 2 wire format of auv-hil: the generated dialect, the codec and the message helpers."""
