//! The fuzz harness of issue 18 (item 7): every kind of input the program reads, fed through the
//! library's own loaders as files on disk.
//!
//! For each kind, one test replays the files of `tests/fuzz_corpus/<kind>/` (inputs that once
//! failed; tests/fuzz_corpus/README.md), a few built-in regressions (nesting 100,000 deep), then
//! `NERFGRASP_FUZZ_CASES` (default 150) structure-aware mutations of valid seed inputs. Every
//! case must end in `Ok` or `Err` (a panic fails it), within [`TIME_BOUND`], and without a single
//! allocation request over [`alloc_probe::LIMIT`] (1 GiB). Each test prints
//! `fuzz <kind>: N cases, ok K, err E (F naming the file), panics P, slowest X ms, largest
//! allocation Y MiB` (N counts the corpus and the built-in cases too; F counts the refusals whose
//! every message names the input's file) and fails listing every failing case: its kind, its
//! index, what went wrong and the first 200 bytes of its input.
//!
//! Mutations know the format: text (JSON, RON, XML, OBJ, MTL, ASCII STL) is cut into numbers,
//! words, punctuation and space, and numbers are replaced (NaN, ±inf, -1, 0, 1e39, 4294967295,
//! 1e300, 400-digit integers...), words and quoted strings swapped, tokens, lines and bracketed
//! blocks or XML elements deleted and duplicated, blocks nested up to 100,000 deep, and
//! format-specific pieces inserted (URDF joint cycles and odd geometry, RON extensions, OBJ and
//! MTL statements); PNGs have their IHDR fields, chunk lengths and chunks rewritten with
//! recomputed CRCs; safetensors files their header length, shapes, offsets, dtypes, metadata
//! (the decoder config) and data (with the checksum recomputed); binary STLs their triangle
//! count and coordinates; and every format gets byte flips, insertions and truncation. The
//! choices come from `arbitrary`'s `Unstructured` over bytes of the project's seeded [`Rng`],
//! so a case index always names the same input (`NERFGRASP_FUZZ_SEED` picks another sequence).
//!
//! Each case runs on a thread of its own with an 8 MiB stack (the size of the main thread, on
//! which the binary loads its inputs): the allocation probe counts per thread, so other tests'
//! allocations are not counted, and a case that never returns is noticed after [`HANG_BOUND`].
//! Its input is written to `$TMPDIR/nerfgrasp-fuzz-failures/<kind>-<index>` before it runs and
//! removed when it passes, so a case that kills the whole process (a stack overflow, an
//! allocation refused by the probe) still leaves its input there. Everything else lives in
//! `$TMPDIR/nerfgrasp-fuzz-<pid>/`, removed at the end.
//!
//! Where things are: `kinds` says what each kind starts from (`seeds`), puts beside its input
//! and loads it with (`loaders`); `corpus` holds the fixed cases replayed first; `mutate` hands
//! a seed to its format's mutator (`text`, over `tokens` and with `pieces`; `png`;
//! `safetensors`; `stl`); `workdir` keeps the files on disk. This file runs the cases, times
//! them, catches their panics and reports.

mod corpus;
mod kinds;
mod loaders;
mod mutate;
mod pieces;
mod png;
mod safetensors;
mod seeds;
mod stl;
mod text;
mod tokens;
mod workdir;

use std::cell::{Cell, RefCell};
use std::io::Write as _;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use arbitrary::Unstructured;
use nerfgrasp::rng::Rng;

use crate::alloc_probe;
use kinds::Kind;
use mutate::{below, mutate};
use workdir::{WorkDir, create_dir, failures_dir};

/// Mutated cases per kind when `NERFGRASP_FUZZ_CASES` is not set.
const DEFAULT_CASES: usize = 150;
/// Longest a case (all the loaders of its kind, one after another) may take.
const TIME_BOUND: Duration = Duration::from_secs(5);
/// How long a case is waited for before it counts as hung and the kind stops.
const HANG_BOUND: Duration = Duration::from_secs(60);
/// Stack of a case's thread: the main thread's, where the binary reads its inputs.
const CASE_STACK: usize = 8 << 20;
/// Bytes of randomness behind one case's choices.
const ENTROPY_BYTES: usize = 4096;
/// The sequence of cases when `NERFGRASP_FUZZ_SEED` is not set.
const DEFAULT_SEED: u64 = 18;

macro_rules! kinds {
    ($($test:ident: $kind:literal),* $(,)?) => {
        /// Every input kind, as named in `tests/fuzz_corpus/`.
        const KINDS: &[&str] = &[$($kind),*];
        $(
            #[test]
            fn $test() {
                run_kind($kind);
            }
        )*
    };
}

kinds! {
    scene_json: "scene",
    camera_json: "camera",
    transforms_json: "transforms",
    grasps_json: "grasps",
    object_record: "object",
    png_image: "png",
    decoder_weights: "weights",
    model_folder: "model",
    urdf: "urdf",
    obj_mesh: "obj",
    mtl_materials: "mtl",
    stl_mesh: "stl",
    scene_script: "script",
}

/// Every folder of the corpus is named after a kind (a misspelt one would never be replayed).
#[test]
fn corpus_folders_name_input_kinds() {
    for entry in std::fs::read_dir(corpus::root()).unwrap() {
        let entry = entry.unwrap();
        if entry.file_type().unwrap().is_dir() {
            let name = entry.file_name().to_string_lossy().into_owned();
            assert!(
                KINDS.contains(&name.as_str()),
                "tests/fuzz_corpus/{name}/ is not an input kind; kinds are {KINDS:?}"
            );
        }
    }
}

fn cases() -> usize {
    match std::env::var("NERFGRASP_FUZZ_CASES") {
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("NERFGRASP_FUZZ_CASES must be a count, got {v:?}")),
        Err(_) => DEFAULT_CASES,
    }
}

fn base_seed() -> u64 {
    match std::env::var("NERFGRASP_FUZZ_SEED") {
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("NERFGRASP_FUZZ_SEED must be a number, got {v:?}")),
        Err(_) => DEFAULT_SEED,
    }
}

/// FNV-1a: gives every kind its own stream of cases, and is the tensor files' checksum
/// (`safetensors` recomputes it).
fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

enum Outcome {
    Accepted,
    /// The loader's error message.
    Refused(String),
    Panic(String),
}

/// What a case's thread sends back.
struct Report {
    outcomes: Vec<Outcome>,
    elapsed: Duration,
    largest: usize,
}

thread_local! {
    /// Set on a case's thread: its panics are reported by the harness, not printed.
    static IN_CASE: Cell<bool> = const { Cell::new(false) };
    /// Where the last panic on this thread happened.
    static PANIC_AT: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Keep the location of a case's panic for its report, and keep it off the output; panics
/// elsewhere go to the hook that was there before.
fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if IN_CASE.with(Cell::get) {
                let at = info
                    .location()
                    .map(|l| format!(" at {}:{}:{}", l.file(), l.line(), l.column()))
                    .unwrap_or_default();
                PANIC_AT.set(Some(at));
            } else {
                previous(info);
            }
        }));
    });
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    let message = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(a panic without a message)".into());
    format!("{message}{}", PANIC_AT.take().unwrap_or_default())
}

#[derive(Default)]
struct Stats {
    cases: usize,
    ok: usize,
    err: usize,
    /// Refusals whose message names the input's file (the rest name another file or none).
    named: usize,
    panics: usize,
    slowest: Duration,
    largest: usize,
    failures: Vec<String>,
    hung: bool,
}

struct Runner<'a> {
    kind: &'a Kind,
    work: &'a WorkDir,
    /// Each seed file's content between cases.
    baseline: Vec<(&'static str, Vec<u8>)>,
    stats: Stats,
}

impl Runner<'_> {
    /// Run the kind's loaders on `input` written as `target`.
    fn case(&mut self, label: &str, target: &'static str, input: &[u8]) {
        let kind = self.kind;
        let saved = if target == kind.seeds[0].file || label.ends_with(target) {
            format!("{}-{label}", kind.name)
        } else {
            format!("{}-{label}.{target}", kind.name)
        };
        // Left there should the case take the whole process down.
        let pending = failures_dir().join(saved);
        create_dir(&failures_dir());
        std::fs::write(&pending, input).unwrap();
        let path = self.work.write(target, input);

        let (send, receive) = mpsc::channel();
        let probes = kind.probes;
        let thread = std::thread::Builder::new()
            .name(format!("fuzz {} {label}", kind.name))
            .stack_size(CASE_STACK)
            .spawn(move || {
                IN_CASE.set(true);
                alloc_probe::start();
                let started = Instant::now();
                let mut outcomes = Vec::with_capacity(probes.len());
                for (name, probe) in probes {
                    outcomes.push(
                        match catch_unwind(AssertUnwindSafe(|| probe(path.as_path()))) {
                            Ok(Ok(())) => Outcome::Accepted,
                            Ok(Err(message)) => Outcome::Refused(message),
                            Err(payload) => Outcome::Panic(format!(
                                "{name} panicked: {}",
                                panic_message(&*payload)
                            )),
                        },
                    );
                }
                let elapsed = started.elapsed();
                let largest = alloc_probe::stop();
                let _ = send.send(Report {
                    outcomes,
                    elapsed,
                    largest,
                });
            })
            .unwrap();

        let stats = &mut self.stats;
        stats.cases += 1;
        let Ok(report) = receive.recv_timeout(HANG_BOUND) else {
            // The thread cannot be stopped: report the case and run no more of this kind.
            stats.hung = true;
            let problem = format!("no result after {} s (hung)", HANG_BOUND.as_secs());
            stats
                .failures
                .push(describe(kind.name, label, &[problem], input, &pending));
            return;
        };
        let _ = thread.join();
        let mut problems: Vec<String> = Vec::new();
        for outcome in &report.outcomes {
            if let Outcome::Panic(message) = outcome {
                problems.push(message.clone());
            }
        }
        if !problems.is_empty() {
            stats.panics += 1;
        } else if report
            .outcomes
            .iter()
            .all(|o| matches!(o, Outcome::Accepted))
        {
            stats.ok += 1;
        } else {
            stats.err += 1;
            let file = std::path::Path::new(target)
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default();
            let named = report.outcomes.iter().all(|o| match o {
                Outcome::Refused(message) => message.contains(&file),
                _ => true,
            });
            stats.named += usize::from(named);
        }
        if report.elapsed > TIME_BOUND {
            problems.push(format!(
                "took {} ms, more than the {} s a case may take",
                report.elapsed.as_millis(),
                TIME_BOUND.as_secs()
            ));
        }
        if report.largest > alloc_probe::LIMIT {
            problems.push(format!(
                "asked for {} bytes in one allocation, more than the {} MiB allowed",
                report.largest,
                alloc_probe::LIMIT >> 20
            ));
        }
        stats.slowest = stats.slowest.max(report.elapsed);
        stats.largest = stats.largest.max(report.largest);
        if problems.is_empty() {
            let _ = std::fs::remove_file(&pending);
        } else {
            stats
                .failures
                .push(describe(kind.name, label, &problems, input, &pending));
        }
        // The next case starts from the seeds' files.
        match self.baseline.iter().find(|(file, _)| *file == target) {
            Some((_, bytes)) => {
                self.work.write(target, bytes);
            }
            None => {
                let _ = std::fs::remove_file(self.work.0.join(target));
            }
        }
    }
}

fn describe(kind: &str, label: &str, problems: &[String], input: &[u8], saved: &Path) -> String {
    let head = String::from_utf8_lossy(&input[..input.len().min(200)]);
    format!(
        "{kind} case {label}: {}\n    input ({} bytes) begins {head:?}\n    saved as {}",
        problems.join("; "),
        input.len(),
        saved.display()
    )
}

fn run_kind(name: &'static str) {
    install_panic_hook();
    let kind = Kind::named(name);
    let work = WorkDir::new(name);
    for (file, bytes) in &kind.fixtures {
        work.write(file, bytes);
    }
    let mut baseline: Vec<(&'static str, Vec<u8>)> = Vec::new();
    for seed in &kind.seeds {
        if !baseline.iter().any(|(file, _)| *file == seed.file) {
            work.write(seed.file, &seed.bytes);
            baseline.push((seed.file, seed.bytes.clone()));
        }
    }
    let mut runner = Runner {
        kind: &kind,
        work: &work,
        baseline,
        stats: Stats::default(),
    };

    for (file, bytes) in corpus::files(name) {
        if runner.stats.hung {
            break;
        }
        runner.case(&file, corpus::target_for(&kind, &file), &bytes);
    }
    for (label, bytes) in corpus::regressions(&kind) {
        if runner.stats.hung {
            break;
        }
        runner.case(label, kind.seeds[0].file, &bytes);
    }
    let stream = base_seed() ^ fnv(name.as_bytes());
    for index in 0..cases() {
        if runner.stats.hung {
            break;
        }
        let mut rng = Rng::stream(stream, index as u64);
        let entropy: Vec<u8> = (0..ENTROPY_BYTES / 8)
            .flat_map(|_| rng.next_u64().to_le_bytes())
            .collect();
        let mut u = Unstructured::new(&entropy);
        let seed = &kind.seeds[below(&mut u, kind.seeds.len()).unwrap_or(0)];
        let input = mutate(seed, &mut u);
        runner.case(&index.to_string(), seed.file, &input);
    }

    let s = &runner.stats;
    let line = format!(
        "fuzz {name}: {} cases, ok {}, err {} ({} naming the file), panics {}, slowest {} ms, largest allocation {:.1} MiB\n",
        s.cases,
        s.ok,
        s.err,
        s.named,
        s.panics,
        s.slowest.as_millis(),
        s.largest as f64 / f64::from(1u32 << 20)
    );
    // Straight to stderr, past the test harness's capture: the line is the run's record.
    let _ = std::io::stderr().write_all(line.as_bytes());
    if !s.failures.is_empty() {
        panic!(
            "{}fuzz {name}: {} failing cases (their inputs are in {}; once fixed, add them to \
             tests/fuzz_corpus/{name}/):\n{}",
            line,
            s.failures.len(),
            failures_dir().display(),
            s.failures.join("\n")
        );
    }
}
