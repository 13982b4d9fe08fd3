"""voxevo workers: pull evaluation jobs over HTTP, simulate them, report results."""
