//! DDS wiring shared by the nodes (filled in by the node-system work).
