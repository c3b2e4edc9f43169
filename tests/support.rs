//! Helpers for the multi-process system tests.
