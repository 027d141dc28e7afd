"""What crosses to the outside: rosbags (and the conventions they carry)."""
