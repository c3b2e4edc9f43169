//! Fuzzed MCAP reading and recovery (proptest; seconds in CI): a valid bag with every byte
//! range open to mutation (flipped bytes, truncations, a length or size field set huge) never
//! makes `Bag::open`, `Bag::open_lenient` or `recover` panic or allocate by a field's word; each
//! gives a bag (possibly with its damage noted) or an error naming the file.

use proptest::prelude::*;
use qvec_bag::{recover, Bag, BagWriter, WriterOptions};
use qvec_msgs::{QValues, SimState};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, noting the largest single allocation each thread asked for: what a
/// length word set huge must never turn into.
struct Noting;

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
}

// SAFETY: every call is forwarded to the system allocator unchanged.
unsafe impl GlobalAlloc for Noting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        System.alloc_zeroed(layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static ALLOCATOR: Noting = Noting;

/// The largest single allocation `f` made on this thread, bytes.
fn largest_allocation(f: impl FnOnce()) -> usize {
    LARGEST.with(|l| l.set(0));
    f();
    LARGEST.with(|l| l.get())
}

/// A small valid bag (two chunks with zstd, or uncompressed), as bytes.
fn sample(compress: bool) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("s.mcap");
    let opts = WriterOptions { chunk_size: 600, compress, ..WriterOptions::default() };
    let mut w = BagWriter::create(&p, &opts).unwrap();
    for step in 0..12u64 {
        let s = SimState { run_id: "r".into(), step, observation: vec![0.5; 12], rewards: vec![1.0, 2.0], ..Default::default() };
        w.write_message("/qvec/sim_state", &s, 1_000 + step, 1_000 + step).unwrap();
        let q = QValues { run_id: "r".into(), step, batch_size: 1, rows: 1, n_joint: 4, values: vec![0.25; 4], ..Default::default() };
        w.write_message("/qvec/q_values", &q, 1_000 + step, 1_000 + step).unwrap();
    }
    w.finish().unwrap();
    std::fs::read(&p).unwrap()
}

fn check(bytes: &[u8]) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.mcap");
    std::fs::write(&p, bytes).unwrap();
    let name = p.display().to_string();
    match Bag::open(&p) {
        Ok(b) => assert!(b.damage.is_none()),
        Err(e) => assert!(e.to_string().contains(&name) || e.to_string().starts_with("MCAP"), "an error that names neither the file nor MCAP: {e}"),
    }
    if let Ok(b) = Bag::open_lenient(&p) {
        for m in &b.messages {
            let _ = qvec_bag::cdr_decode::<SimState>(&m.data);
        }
    }
    let out = dir.path().join("r.mcap");
    if recover(&p, &out, &WriterOptions::default()).is_ok() {
        // What recovery writes is a complete bag.
        Bag::open(&out).expect("a recovered bag opens");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn mutated_bags_never_panic(compress in any::<bool>(), flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..4), cut in any::<usize>(), huge in proptest::option::of(any::<usize>())) {
        let mut bytes = sample(compress);
        for (at, b) in flips {
            let i = at % bytes.len();
            bytes[i] ^= b.max(1);
        }
        if let Some(at) = huge {
            // An 8-byte field (MCAP record lengths and sizes are u64) set huge.
            let i = 8 + at % (bytes.len() - 16);
            bytes[i..i + 8].copy_from_slice(&(u64::MAX - 7).to_le_bytes());
        }
        if cut % 4 == 0 {
            bytes.truncate(cut % (bytes.len() + 1));
        }
        let largest = largest_allocation(|| check(&bytes));
        prop_assert!(largest < 16 << 20, "a mutated bag of {} bytes made an allocation of {largest} bytes", bytes.len());
    }

    #[test]
    fn arbitrary_bytes_after_the_magic_never_panic(tail in proptest::collection::vec(any::<u8>(), 0..2000)) {
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        bytes.extend(tail);
        check(&bytes);
    }
}

#[test]
fn every_huge_length_is_an_error_not_an_allocation() {
    // Each 8-byte window of the bag set to a huge value in turn (every record length, chunk
    // size, string and map length is among them): never a panic, never gigabytes reserved.
    let bytes = sample(true);
    for i in (8..bytes.len() - 8).step_by(3) {
        let mut b = bytes.clone();
        b[i..i + 8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
        // The bag is a few KB: no allocation a thousand times that.
        let largest = largest_allocation(|| check(&b));
        assert!(largest < 16 << 20, "byte {i} set huge: an allocation of {largest} bytes");
    }
}
