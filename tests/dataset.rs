//! `sss gen-data` as users run it: determinism across thread counts, resuming
//! after kill -9, and meshes folders with bad content.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn sss() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sss"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sss-dataset-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn gen(out: &Path, configs: usize, threads: usize, extra: &[&str]) -> std::process::Output {
    let output = sss()
        .args([
            "--threads",
            &threads.to_string(),
            "gen-data",
            "--configs",
            &configs.to_string(),
            "--seed",
            "7",
        ])
        .args(["--shard-configs", "256", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    output
}

/// Every file of every shard plus the manifest, by relative path.
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path.strip_prefix(dir).unwrap().display().to_string();
                files.push((rel, std::fs::read(&path).unwrap()));
            }
        }
    }
    files.sort();
    files
}

#[test]
fn same_seed_gives_identical_bytes_whatever_the_thread_count() {
    let (one, two) = (scratch("one"), scratch("two"));
    gen(&one, 600, 1, &[]);
    gen(&two, 600, 2, &[]);
    let (a, b) = (contents(&one), contents(&two));
    assert_eq!(a.len(), 3 * 8 + 1, "three shards of eight files and a manifest");
    for ((name_a, bytes_a), (name_b, bytes_b)) in a.iter().zip(&b) {
        assert_eq!(name_a, name_b);
        assert!(bytes_a == bytes_b, "{name_a} differs between 1 and 2 threads");
    }
    // A different seed is a different data set.
    let other = scratch("other");
    let out = sss()
        .args([
            "gen-data",
            "--configs",
            "256",
            "--seed",
            "8",
            "--shard-configs",
            "256",
            "--out",
        ])
        .arg(&other)
        .output()
        .unwrap();
    assert!(out.status.success());
    let first = |files: &[(String, Vec<u8>)]| files.iter().find(|(n, _)| n.ends_with("exits.npy")).unwrap().1.clone();
    assert_ne!(first(&a), first(&contents(&other)));
}

#[test]
fn resumes_after_kill_minus_nine() {
    let reference = scratch("reference");
    gen(&reference, 2048, 2, &[]);
    let killed = scratch("killed");
    let mut child = sss()
        .args([
            "gen-data",
            "--configs",
            "2048",
            "--seed",
            "7",
            "--shard-configs",
            "256",
            "--out",
        ])
        .arg(&killed)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill once the first shard is in place and the run is mid-way.
    let start = Instant::now();
    while !killed.join("shard-00001").exists() && start.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    // Nothing half-written is visible: every shard folder is complete.
    for entry in std::fs::read_dir(&killed).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if name.starts_with("shard-") {
            assert!(
                path.join("stats.json").exists() && path.join("configs.npy").exists(),
                "{name} incomplete"
            );
        }
    }
    assert!(
        !killed.join("shard-00007").exists(),
        "the run finished before it was killed"
    );
    gen(&killed, 2048, 2, &[]);
    assert!(
        contents(&killed) == contents(&reference),
        "resumed run differs from an uninterrupted one"
    );
}

/// A resume with other parameters would keep the finished shards as they are
/// and describe them with the new parameters: it is refused before any work.
#[test]
fn resume_with_other_parameters_is_refused() {
    let out = scratch("other-parameters");
    gen(&out, 512, 2, &["--exits", "4"]);
    std::fs::remove_dir_all(out.join("shard-00001")).unwrap();
    for (exits, seed, change) in [("8", "7", "exits_per_config 4, now 8"), ("4", "8", "seed 7, now 8")] {
        let output = sss()
            .args(["gen-data", "--configs", "512", "--shard-configs", "256"])
            .args(["--exits", exits, "--seed", seed, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{change}: resumed");
        assert!(stderr.contains("shard-00000") && stderr.contains(change), "{stderr}");
        assert!(!out.join("shard-00001").exists(), "{change}: generated a shard");
    }
    gen(&out, 512, 2, &["--exits", "4"]);
    assert!(out.join("shard-00001").is_dir());
}

/// A finished shard whose arrays were damaged after it was renamed into place
/// (cut short, or replaced by another shape or dtype) is not kept by a resume.
#[test]
fn resume_refuses_damaged_shards() {
    let out = scratch("damaged");
    gen(&out, 512, 2, &["--exits", "4"]);
    std::fs::remove_dir_all(out.join("shard-00001")).unwrap();
    let features = out.join("shard-00000").join("features.npy");
    let intact = std::fs::read(&features).unwrap();
    let resume = || {
        let output = sss()
            .args([
                "gen-data",
                "--configs",
                "512",
                "--shard-configs",
                "256",
                "--exits",
                "4",
                "--seed",
                "7",
            ])
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(!output.status.success(), "resumed over a damaged shard");
        String::from_utf8_lossy(&output.stderr).into_owned()
    };
    std::fs::write(&features, &intact[..intact.len() - 4]).unwrap();
    let stderr = resume();
    assert!(
        stderr.contains("features.npy") && stderr.contains("bytes, where its shape"),
        "{stderr}"
    );
    std::fs::write(&features, &intact).unwrap();
    let shard = out.join("shard-00000");
    let exits = std::fs::read(shard.join("exits.npy")).unwrap();
    std::fs::copy(shard.join("absorption.npy"), shard.join("exits.npy")).unwrap();
    let stderr = resume();
    assert!(
        stderr.contains("exits.npy") && stderr.contains("but its stats.json describes"),
        "{stderr}"
    );
    std::fs::write(shard.join("exits.npy"), exits).unwrap();
    std::fs::copy(shard.join("absorption.npy"), shard.join("split.npy")).unwrap();
    let stderr = resume();
    assert!(
        stderr.contains("split.npy") && stderr.contains("dtype '<f4', expected '|u1'"),
        "{stderr}"
    );
    assert!(!out.join("shard-00001").exists(), "generated a shard");
}

#[test]
fn meshes_folder_with_open_and_broken_meshes() {
    let meshes = scratch("meshes");
    // A closed cube, an open tetrahedron (a face missing) and a broken file.
    let cube = "v -1 -1 -1\nv 1 -1 -1\nv -1 1 -1\nv 1 1 -1\nv -1 -1 1\nv 1 -1 1\nv -1 1 1\nv 1 1 1\n\
                f 1 3 4\nf 1 4 2\nf 5 6 8\nf 5 8 7\nf 1 2 6\nf 1 6 5\nf 3 7 8\nf 3 8 4\nf 1 5 7\nf 1 7 3\nf 2 4 8\nf 2 8 6\n";
    std::fs::write(meshes.join("cube.obj"), cube).unwrap();
    std::fs::write(
        meshes.join("open.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\n",
    )
    .unwrap();
    std::fs::write(meshes.join("broken.obj"), "v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let out = scratch("with-meshes");
    let run = gen(&out, 256, 2, &["--meshes", meshes.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("open.obj") && stderr.contains("boundary edges"),
        "{stderr}"
    );
    assert!(
        stderr.contains("broken.obj") && stderr.contains("non-finite"),
        "{stderr}"
    );
    let manifest = std::fs::read_to_string(out.join("manifest.json")).unwrap();
    assert!(manifest.contains("cube.obj") && manifest.contains("open.obj") && manifest.contains("broken.obj"));
    // The evaluation folder is refused outright.
    let eval = meshes.join("eval");
    std::fs::create_dir_all(&eval).unwrap();
    let refused = sss()
        .args(["gen-data", "--configs", "64", "--out"])
        .arg(scratch("refused"))
        .arg("--meshes")
        .arg(&eval)
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("evaluation meshes"));
}
