//! Plots of training returns from bags and CSVs (mean and band over seeds), drawn for real:
//! the set-up installs the font.

use qvec_bag::{self as bag, BagWriter, WriterOptions};
use qvec_msgs::{Header, SimState, Time};
use std::collections::BTreeMap;
use std::path::Path;

/// A bag of `episodes` x `steps` SimStates with rewards (1, 2), as the recorder writes them.
fn write_bag(path: &Path, episodes: u64, steps: u64) {
    let mut w = BagWriter::create(path, &WriterOptions::default()).unwrap();
    w.write_metadata(bag::RUN_METADATA, BTreeMap::new()).unwrap();
    let mut t_ns = 1_000_000_000u64;
    for e in 0..episodes {
        for t in 0..=steps {
            let s = SimState {
                header: Header { stamp: Time { sec: 1, nanosec: t as u32 }, frame_id: String::new() },
                run_id: "t".into(),
                episode: e,
                step: t,
                rewards: if t == 0 { vec![] } else { vec![1.0, 2.0] },
                done: t == steps,
                truncated: t == steps,
                ..Default::default()
            };
            w.write_message("/qvec/sim_state", &s, t_ns, t_ns).unwrap();
            t_ns += 1_000_000;
        }
        w.flush().unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn plot_from_bag_and_csv_with_mean_band() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.mcap");
    write_bag(&p, 5, 4);
    let csv1 = dir.path().join("r1.csv");
    let csv2 = dir.path().join("r2.csv");
    std::fs::write(&csv1, "episode,steps,return_0,return_1,total,wall_s\n0,10,1,2,3,0.1\n1,10,2,3,5,0.1\n2,10,3,4,7,0.1\n").unwrap();
    std::fs::write(&csv2, "episode,steps,return_0,return_1,total,wall_s\n0,10,3,2,5,0.1\n1,10,4,3,7,0.1\n2,10,5,6,11,0.1\n").unwrap();
    let r = qvec_tools::plot::load(&csv1).unwrap();
    assert_eq!(r.agents, vec![vec![1.0, 2.0, 3.0], vec![2.0, 3.0, 4.0]]);
    let cs = qvec_tools::plot::curves(&[r, qvec_tools::plot::load(&csv2).unwrap()], 1).unwrap();
    assert_eq!(cs.len(), 3);
    assert_eq!(cs[0].0, "left arm");
    assert_eq!(cs[2].2[0].1, 4.0); // mean total of episode 0
    // The set-up installs a font (launch_scripts/setup.sh: fonts-dejavu-core): no skipping.
    qvec_tools::plot::find_font().unwrap_or_else(|e| panic!("no font for the plots ({e:#}); run launch_scripts/setup.sh"));
    for (inputs, stem) in [(vec![p.clone()], "bag"), (vec![csv1.clone(), csv2.clone()], "seeds")] {
        let args = qvec_tools::plot::PlotArgs { inputs, out: dir.path().join(stem), title: None, smooth: 1, size: "640,400".into() };
        let files = qvec_tools::plot::plot(&args).unwrap();
        assert_eq!(files.len(), 2);
        let png = std::fs::read(&files[0]).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let svg = std::fs::read_to_string(&files[1]).unwrap();
        assert!(svg.contains("<svg") && svg.contains("left arm") && svg.contains("total"));
    }
    // A CSV without returns is a clear error.
    std::fs::write(&csv1, "a,b\n1,2\n").unwrap();
    assert!(format!("{:#}", qvec_tools::plot::load(&csv1).unwrap_err()).contains("episode"));
}

