//! Message types (filled in by the node-system work).
