//! Damaged bags: recovery never touches its input and keeps every chunk that verifies, readers
//! check every CRC MCAP provides, and `--force` replaces nothing but a bag.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::AtomicBool;

use mountsim::bag::reader::read_file;
use mountsim::bag::{Bag, ReadMode};
use mountsim::config::builtin;
use mountsim::engine::EngineKind;
use mountsim::run::OfflineRun;

mod common;
use common::Rng;

const BIN: &str = env!("CARGO_BIN_EXE_mountsim");

/// One stored message: topic, log time, payload.
type Stored = (String, u64, Vec<u8>);
/// Damage done to a file in place.
type Damage = Box<dyn Fn(&Path)>;

/// A b0 run of `seconds` on the linear engine (5 messages per tick, ~10 000 per chunk).
fn record(seconds: f64, dir: &Path) {
    let config = builtin("b0").unwrap().unwrap();
    OfflineRun {
        config: &config,
        engine: EngineKind::Linear,
        substeps: None,
        duration_s: seconds,
        record: Some(dir),
        overwrite: false,
    }
    .run(&AtomicBool::new(false), |_, _| {})
    .unwrap();
}

fn messages(bag: &Path, mode: ReadMode) -> Vec<Stored> {
    let mut out = Vec::new();
    Bag::open(bag)
        .unwrap()
        .for_each_message_in(mode, |m| {
            out.push((m.topic().to_string(), m.log_time, m.data.to_vec()));
            Ok(())
        })
        .unwrap();
    out
}

/// (offset, record length, messages) of each chunk, from the summary.
fn chunks(file: &Path) -> Vec<(u64, u64, usize)> {
    let bytes = std::fs::read(file).unwrap();
    let summary = mcap::read::Summary::read(&bytes).unwrap().unwrap();
    summary
        .chunk_indexes
        .iter()
        .map(|c| {
            let count = summary.stream_chunk(&bytes, c).unwrap().count();
            (c.chunk_start_offset, c.chunk_length, count)
        })
        .collect()
}

fn mountsim(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(snapshot(&path));
        } else {
            files.insert(path.clone(), std::fs::read(&path).unwrap());
        }
    }
    files
}

fn flip(file: &Path, offset: u64, bit: u8) {
    let mut bytes = std::fs::read(file).unwrap();
    bytes[offset as usize] ^= 1 << bit;
    std::fs::write(file, bytes).unwrap();
}

/// A recorded bag at `root/NAME` and its messages.
fn fixture(root: &Path, name: &str, seconds: f64) -> (PathBuf, PathBuf, Vec<Stored>) {
    let dir = root.join(name);
    record(seconds, &dir);
    let file = dir.join(format!("{name}_0.mcap"));
    let all = messages(&dir, ReadMode::Strict);
    (dir, file, all)
}

/// Runs `bag recover` on `input` and checks the input is byte-for-byte what it was.
fn recover(input: &Path, out: &Path) -> Output {
    let root = input.parent().unwrap();
    let before = snapshot(root);
    let output = mountsim(&[
        "bag",
        "recover",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let mut after = snapshot(root);
    after.retain(|p, _| !p.starts_with(out));
    assert!(
        before == after,
        "recover modified its input or left files beside it: {}",
        text(&output)
    );
    output
}

#[test]
fn recovery_keeps_every_chunk_that_verifies_and_never_modifies_its_input() {
    let root = tempfile::tempdir().unwrap();
    let (_, original_file, all) = fixture(root.path(), "run", 4.0);
    let index = chunks(&original_file);
    assert!(index.len() >= 5, "{} chunks", index.len());
    // Messages are stored in order, chunk after chunk.
    let range = |c: usize| {
        let start: usize = index[..c].iter().map(|i| i.2).sum();
        start..start + index[c].2
    };
    let in_chunk = |c: usize| all[range(c)].to_vec();
    let without = |c: usize| [&all[..range(c).start], &all[range(c).end..]].concat();
    assert_eq!(index.iter().map(|i| i.2).sum::<usize>(), all.len());
    // Where the damage is → what must survive.
    let chunk1_crc = index[0].0 + 9 + 24; // opcode, length, start, end, uncompressed_size
    let cases: Vec<(&str, Damage, Vec<Stored>)> = vec![
        ("magic", Box::new(|f: &Path| flip(f, 1, 3)), all.clone()),
        (
            "chunk 1's CRC field",
            Box::new(move |f: &Path| flip(f, chunk1_crc, 0)),
            without(0),
        ),
        (
            "inside chunk 2",
            {
                let (at, len, _) = index[1];
                Box::new(move |f: &Path| flip(f, at + len / 2, 5))
            },
            without(1),
        ),
        (
            "chunk 2's length field",
            {
                let at = index[1].0;
                Box::new(move |f: &Path| flip(f, at + 6, 2))
            },
            without(1),
        ),
        (
            "truncated inside chunk 3",
            {
                let (at, len, _) = index[2];
                Box::new(move |f: &Path| {
                    let bytes = std::fs::read(f).unwrap();
                    std::fs::write(f, &bytes[..(at + len / 3) as usize]).unwrap();
                })
            },
            [in_chunk(0), in_chunk(1)].concat(),
        ),
    ];
    for (i, (what, damage, expected)) in cases.iter().enumerate() {
        let case = root.path().join(format!("case{i}"));
        std::fs::create_dir(&case).unwrap();
        let bag = case.join("run");
        std::fs::create_dir(&bag).unwrap();
        for name in ["metadata.yaml", "run_0.mcap"] {
            std::fs::copy(original_file.parent().unwrap().join(name), bag.join(name)).unwrap();
        }
        damage(&bag.join("run_0.mcap"));
        // A damaged bag is an error for the strict readers, never silently read.
        let info = mountsim(&["bag", "info", bag.to_str().unwrap()]);
        assert!(!info.status.success(), "{what}: bag info exit 0");
        assert!(text(&info).contains("offset"), "{what}: {}", text(&info));

        let out = case.join("rebuilt");
        let result = recover(&bag, &out);
        assert!(result.status.success(), "{what}: {}", text(&result));
        let kept = messages(&out, ReadMode::Strict);
        assert_eq!(kept.len(), expected.len(), "{what}: {}", text(&result));
        assert!(
            kept == *expected,
            "{what}: not the intact messages in order"
        );
        if kept.len() < all.len() {
            assert!(
                text(&result).contains("dropped at offset"),
                "{what}: the loss is reported with its offset: {}",
                text(&result)
            );
        }
        // The rebuilt bag is a finished rosbag2 bag that agrees with itself.
        let info = Bag::open(&out).unwrap().info.unwrap();
        assert_eq!(info.message_count, kept.len() as u64, "{what}");
    }
}

/// Rewrites `source`'s messages into `target` with other MCAP writer settings.
fn rewrite(source: &Path, target: &Path, options: mcap::WriteOptions) {
    let file = std::fs::File::create(target).unwrap();
    let mut out = options
        .profile("ros2")
        .create(std::io::BufWriter::new(file))
        .unwrap();
    let mut ids = BTreeMap::new();
    Bag::open(source)
        .unwrap()
        .for_each_message(|m| {
            let id = *ids.entry(m.channel.id).or_insert_with(|| {
                let s = &m.channel.schema;
                let schema = out.add_schema(&s.name, &s.encoding, &s.data).unwrap();
                out.add_channel(schema, &m.channel.topic, "cdr", &m.channel.metadata)
                    .unwrap()
            });
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence: 0,
                log_time: m.log_time,
                publish_time: m.publish_time,
            };
            out.write_to_known_channel(&header, m.data).unwrap();
            Ok(())
        })
        .unwrap();
    out.finish().unwrap();
}

#[test]
fn every_compression_and_unchunked_files_are_read_and_recovered() {
    let root = tempfile::tempdir().unwrap();
    let (dir, _, all) = fixture(root.path(), "src", 1.0);
    let variants = [
        (
            "lz4",
            mcap::WriteOptions::new().compression(Some(mcap::Compression::Lz4)),
        ),
        ("none", mcap::WriteOptions::new().compression(None)),
        ("unchunked", mcap::WriteOptions::new().use_chunks(false)),
    ];
    for (name, options) in variants {
        let file = root.path().join(format!("{name}.mcap"));
        rewrite(&dir, &file, options);
        assert!(
            messages(&file, ReadMode::Strict) == all,
            "{name}: strict read"
        );
        let out = root.path().join(format!("{name}-out"));
        let result = recover(&file, &out);
        assert!(result.status.success(), "{name}: {}", text(&result));
        assert!(messages(&out, ReadMode::Strict) == all, "{name}: recovered");
    }
}

#[test]
fn a_split_bag_is_recovered_file_by_file_and_unknown_files_are_left_alone() {
    let root = tempfile::tempdir().unwrap();
    let (a, _, first) = fixture(root.path(), "a", 0.5);
    let (b, _, second) = fixture(root.path(), "b", 0.5);
    let split = root.path().join("split");
    std::fs::create_dir(&split).unwrap();
    std::fs::copy(a.join("a_0.mcap"), split.join("split_0.mcap")).unwrap();
    std::fs::copy(b.join("b_0.mcap"), split.join("split_1.mcap")).unwrap();
    std::fs::write(split.join("notes.txt"), "lab notes, not a bag").unwrap();
    // A crash lost metadata.yaml's second file; it lists a text file instead.
    let mut info = Bag::open(&a).unwrap().info.unwrap();
    info.relative_file_paths = vec!["split_0.mcap".into(), "notes.txt".into()];
    std::fs::write(split.join("metadata.yaml"), info.to_yaml()).unwrap();

    let out = root.path().join("split-out");
    let result = recover(&split, &out);
    assert!(result.status.success(), "{}", text(&result));
    assert!(
        text(&result).contains("notes.txt: not read"),
        "{}",
        text(&result)
    );
    let rebuilt = Bag::open(&out).unwrap();
    assert_eq!(rebuilt.files.len(), 2, "one output file per input file");
    let info = rebuilt.info.unwrap();
    assert_eq!(info.files.len(), 2);
    assert_eq!(info.message_count, (first.len() + second.len()) as u64);
    assert!(messages(&out, ReadMode::Strict) == [first, second].concat());
    assert_eq!(
        std::fs::read_to_string(split.join("notes.txt")).unwrap(),
        "lab notes, not a bag"
    );
}

#[test]
fn a_failed_recovery_leaves_nothing_behind() {
    let root = tempfile::tempdir().unwrap();
    let bag = root.path().join("junk");
    std::fs::create_dir(&bag).unwrap();
    std::fs::write(bag.join("junk_0.mcap"), vec![0x5a; 4096]).unwrap();
    let out = root.path().join("junk-out");
    let result = recover(&bag, &out);
    assert!(!result.status.success());
    assert!(
        text(&result).contains("no intact message"),
        "{}",
        text(&result)
    );
    assert!(!out.exists());
    let names: Vec<_> = std::fs::read_dir(root.path()).unwrap().collect();
    assert_eq!(names.len(), 1, "only the input is left: {names:?}");

    // An existing output, and an output inside the input, are refused.
    let (good, _, _) = fixture(root.path(), "good", 0.1);
    let taken = root.path().join("taken");
    std::fs::create_dir(&taken).unwrap();
    assert!(text(&recover(&good, &taken)).contains("already exists"));
    let inside = good.join("inside");
    let result = mountsim(&[
        "bag",
        "recover",
        good.to_str().unwrap(),
        "--out",
        inside.to_str().unwrap(),
    ]);
    assert!(!result.status.success());
    assert!(!inside.exists());
    // Without --out, the rebuilt bag goes beside the input, named after it.
    let result = mountsim(&["bag", "recover", good.to_str().unwrap()]);
    assert!(result.status.success(), "{}", text(&result));
    let beside = root.path().join("good-recovered");
    assert!(beside.join("good-recovered_0.mcap").is_file());
    assert!(Bag::open(&beside).unwrap().info.is_some());
}

#[test]
fn every_single_bit_flip_is_detected_by_the_strict_reader() {
    let root = tempfile::tempdir().unwrap();
    let (_, file, _) = fixture(root.path(), "flip", 1.0);
    let pristine = std::fs::read(&file).unwrap();
    let damaged = root.path().join("damaged.mcap");
    // Seeded positions over the whole file: header, chunks, indexes, summary, footer, magic.
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut undetected = Vec::new();
    for _ in 0..300 {
        let offset = rng.below(pristine.len());
        let bit = rng.below(8);
        let mut bytes = pristine.clone();
        bytes[offset] ^= 1 << bit;
        std::fs::write(&damaged, &bytes).unwrap();
        if read_file(&damaged, ReadMode::Strict, &mut |_| Ok(())).is_ok() {
            undetected.push(offset);
        }
    }
    assert!(
        undetected.is_empty(),
        "flips at {undetected:?} were read as intact"
    );
}

#[test]
fn a_lying_uncompressed_size_is_an_error_and_skipping_reports_it() {
    let root = tempfile::tempdir().unwrap();
    let (bag, file, all) = fixture(root.path(), "size", 4.0);
    let index = chunks(&file);
    let mut bytes = std::fs::read(&file).unwrap();
    let at = (index[1].0 + 9 + 16) as usize; // uncompressed_size of chunk 2
    bytes[at..at + 8].copy_from_slice(&0u64.to_le_bytes());
    std::fs::write(&file, bytes).unwrap();
    let strict = mountsim(&["bag", "info", bag.to_str().unwrap()]);
    assert!(!strict.status.success());
    let lenient = mountsim(&["bag", "info", bag.to_str().unwrap(), "--skip-damaged"]);
    assert!(lenient.status.success(), "{}", text(&lenient));
    assert!(text(&lenient).contains(&format!("skipped at offset {}", index[1].0)));
    let kept = messages(&bag, ReadMode::SkipDamaged);
    assert!(kept.len() < all.len() && kept.len() > all.len() / 2);
    // fft, likewise: an error, or with the flag a result and a warning.
    let fft = ["fft", bag.to_str().unwrap(), "--input", "torque.x"];
    assert!(!mountsim(&fft).status.success());
    let skipping = mountsim(&[&fft[..], &["--skip-damaged"]].concat());
    assert!(skipping.status.success(), "{}", text(&skipping));
    assert!(text(&skipping).contains("skipped at offset"));
}

#[test]
fn force_replaces_only_a_bag() {
    let root = tempfile::tempdir().unwrap();
    let run = |dir: &Path| {
        mountsim(&[
            "run",
            "a0",
            "--offline",
            "--duration",
            "0.01",
            "--engine",
            "linear",
            "--record",
            dir.to_str().unwrap(),
            "--force",
        ])
    };
    let thesis = root.path().join("data.mcap");
    std::fs::create_dir(&thesis).unwrap();
    std::fs::write(thesis.join("thesis.tex"), "years of work").unwrap();
    let foreign = root.path().join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("metadata.yaml"), "someone: else's\n").unwrap();
    let loose = root.path().join("loose");
    std::fs::create_dir(&loose).unwrap();
    std::fs::write(loose.join("lidar.mcap"), b"\x89MCAP0\r\nlidar").unwrap();
    std::fs::write(loose.join("camera.mcap"), b"\x89MCAP0\r\ncamera").unwrap();
    let (bag, _, _) = fixture(root.path(), "bag", 0.01);
    let extra = root.path().join("extra");
    std::fs::create_dir(&extra).unwrap();
    for entry in std::fs::read_dir(&bag).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, extra.join(path.file_name().unwrap())).unwrap();
    }
    std::fs::write(extra.join("calibration.csv"), "1,2,3").unwrap();
    for dir in [&thesis, &foreign, &loose, &extra] {
        let before = snapshot(dir);
        let out = run(dir);
        assert!(!out.status.success(), "{}", dir.display());
        assert!(
            text(&out).contains("nothing was deleted"),
            "{}: {}",
            dir.display(),
            text(&out)
        );
        assert!(snapshot(dir) == before, "{} was changed", dir.display());
    }
    let out = run(&bag);
    assert!(out.status.success(), "{}", text(&out));
}

/// One `.mcap` file alone (a bag whose metadata.yaml was lost, or one file of a split bag) is
/// recovered into a whole bag: every message, and a metadata.yaml that lists its file.
#[test]
fn one_mcap_file_alone_is_recovered_into_a_whole_bag() {
    let root = tempfile::tempdir().unwrap();
    let (_, file, all) = fixture(root.path(), "lone", 0.5);
    let out = root.path().join("whole");
    let result = recover(&file, &out);
    assert!(result.status.success(), "{}", text(&result));
    let bag = Bag::open(&out).unwrap();
    let info = bag.info.as_ref().expect("a metadata.yaml");
    assert_eq!(info.relative_file_paths, vec!["whole_0.mcap".to_string()]);
    assert_eq!(info.message_count, all.len() as u64);
    assert_eq!(messages(&out, ReadMode::Strict), all);
}
