"""DH robot files to URDF: parse a robot file, emit a URDF. Never imports taskctl."""
