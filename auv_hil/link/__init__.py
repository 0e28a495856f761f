"""The MAVLink link: wire format, transports, and the link layer both services use."""
