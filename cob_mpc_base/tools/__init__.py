"""Command-line tools of cob_mpc_base (comparison, bag replay, live bag tools, demo)."""
