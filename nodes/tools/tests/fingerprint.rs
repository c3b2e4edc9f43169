//! The golden numerics fingerprint: docs/results/fingerprint.txt holds the fingerprint of the
//! code that made the committed results (qvec_tools::fingerprint). When the code computes
//! another, the committed results are no longer what it makes, and that must be a decision
//! taken with a rerun, not an accident.

use qvec_tools::fingerprint::{self, Fingerprint, GOLDEN};

#[test]
fn the_code_computes_the_fingerprint_of_the_committed_results() {
    let root = qvec_tools::launch::repo_root().expect("the repository");
    let path = root.join(GOLDEN);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let golden = Fingerprint::parse(&text).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
    let now = fingerprint::current().expect("this build's fingerprint");
    assert!(
        now.digest == golden.digest,
        "this code's numerics fingerprint {} differs from {GOLDEN}'s {}, the fingerprint of the code that made the committed \
         results (parts that differ: {}; what each part computes: qvec_tools::fingerprint).\n\
         The change moves the numbers that runs compute: the committed results (docs/results/runs/, docs/results.md) are no \
         longer what this code makes, and `qvec reproduce` marks every one of them outdated.\n\
         If the change is meant: rerun the affected cells (`launch_scripts/reproduce.sh --cells CELLS --seeds A-B` reruns every \
         outdated result of them), then write {GOLDEN} with `qvec fingerprint --write-golden`, in the same commit as the results.\n\
         If it is not: the parts named above say where the numbers moved.",
        now.short(),
        golden.short(),
        now.differing(&golden).join(", ")
    );
}

/// The fingerprint does not depend on the thread, nor on what the thread computed before:
/// libtorch runs on one intra-op thread wherever it is computed.
#[test]
fn the_fingerprint_is_the_same_in_another_thread() {
    let root = qvec_tools::launch::repo_root().expect("the repository");
    let here = fingerprint::current().expect("this build's fingerprint").clone();
    let there = std::thread::spawn(move || {
        // Torch work before the fingerprint's, at the thread's default thread count.
        let t = tch::Tensor::from_slice(&vec![0.1f32; 1 << 16]);
        let _ = (&t * &t).sum(tch::Kind::Float).double_value(&[]);
        fingerprint::compute(&root).expect("the fingerprint")
    })
    .join()
    .expect("the thread");
    assert_eq!(there, here);
}
