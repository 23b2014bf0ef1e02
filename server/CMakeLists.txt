# The study service (HTTP job server, SQLite queue, HDF5 results) lives here; see issue 5.
