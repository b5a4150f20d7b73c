"""What both the host and the emulated box need in order to run, and nothing about either:
the event-loop runner (uvloop where installed), the garbage-collector guard for the real-time
path, and the command-line options of the real-time protocol's packet sizes."""
