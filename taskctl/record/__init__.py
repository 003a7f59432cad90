"""Recordings: Rerun .rrd writing, reading and viewing (the only package that imports rerun)."""
