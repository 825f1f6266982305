"""The kernel both processes import: the vehicle model (Table 7, eq 1), geometry, the node loop and process plumbing.

It imports only `link.wire` below it; see docs/architecture.md."""
