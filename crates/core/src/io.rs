//! Atomic file writes: results and checkpoints are written to a temporary file beside the target
//! and renamed over it, so a reader (or a resumed run) never sees half a file.

use std::path::Path;

/// Write `bytes` to `path` atomically, creating the parent folder if needed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// Write `path` atomically by streaming into its temporary with `fill` (for files too large to
/// hold twice in memory), creating the parent folder if needed.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)?;
    // Unique per write (several threads may write at once); `.tmp.<pid>` last, so that a later run
    // can tell a dead process's leftovers from a live one's.
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = parent.join(format!(
        ".{}.{n}.tmp.{}",
        path.file_name().unwrap_or_default().to_string_lossy(),
        std::process::id()
    ));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        fill(&mut f)?;
        // On disk before the rename makes it visible, and the rename on disk before we return.
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        std::fs::File::open(parent)?.sync_all()
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// The first number of `settings` (an experiment file's parsed sections, every nested one
/// included) that is NaN or ±inf, with its dotted path (`sequencer.control.speed`,
/// `scene.cube_pos[1]`); `None` when every number is finite. TOML can write `nan` and `inf`, so a
/// file can carry them into any setting; no setting of this project means anything by them.
pub fn first_non_finite<T: serde::Serialize>(settings: &T) -> Option<(String, f64)> {
    fn walk(v: &toml::Value, path: &str) -> Option<(String, f64)> {
        match v {
            toml::Value::Float(f) if !f.is_finite() => Some((path.to_string(), *f)),
            toml::Value::Array(a) => a
                .iter()
                .enumerate()
                .find_map(|(i, x)| walk(x, &format!("{path}[{i}]"))),
            toml::Value::Table(t) => t.iter().find_map(|(k, x)| {
                walk(
                    x,
                    &if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    },
                )
            }),
            _ => None,
        }
    }
    walk(&toml::Value::try_from(settings).ok()?, "")
}

/// Check a name that becomes part of a file path (an experiment's results, a robot log): 1 to 64
/// characters of `a-z`, `0-9`, `_` and `-`, so it can name nothing outside its folder.
pub fn check_name(what: &'static str, name: &str) -> Result<(), crate::CoreError> {
    let ok = (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(crate::CoreError::BadName {
            what,
            name: name.into(),
        })
    }
}

/// Remove the temporaries (`.<name>[.<n>].tmp.<pid>[.<ext>]`, files or folders) that killed
/// processes left in `dir`: those whose process is gone. A live process's temporaries are left
/// alone, so two runs on one folder never delete each other's work in progress.
pub fn remove_stale_temporaries(dir: &Path) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.filter_map(|e| e.ok()) {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some((_, rest)) = name.rsplit_once(".tmp.") else {
            continue;
        };
        let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
        let Ok(pid) = digits.parse::<u32>() else {
            continue;
        };
        if name.starts_with('.')
            && pid != std::process::id()
            && !Path::new(&format!("/proc/{pid}")).exists()
        {
            let p = e.path();
            let _ = if p.is_dir() {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
        }
    }
}

/// Remove every temporary of the unit `name` in `dir` (`.<name>` + `.tmp.` anywhere after it),
/// whichever process left it. For the holder of `name`'s [`WorkLock`] only: no other process may be
/// writing them, on this machine or another sharing the folder, where a process id says nothing.
pub fn remove_temporaries_of(dir: &Path, name: &str) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let prefix = format!(".{name}.");
    for e in rd.filter_map(|e| e.ok()) {
        let file = e.file_name().to_string_lossy().into_owned();
        if file.starts_with(&prefix) && file.contains(".tmp.") {
            let p = e.path();
            let _ = if p.is_dir() {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
        }
    }
}

/// A text field of a CSV file, RFC 4180 and safe to open in a spreadsheet: quoted (inner quotes
/// doubled) when it holds a comma, quote or line break, and prefixed with `'` when it would start a
/// formula (`=`, `+`, `-`, `@`, tab, CR). For text only; numbers are written as they are.
pub fn csv_text(field: &str) -> String {
    let safe = if field.starts_with(['=', '+', '-', '@', '\t', '\r']) {
        format!("'{field}")
    } else {
        field.to_string()
    };
    if safe.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", safe.replace('"', "\"\""))
    } else {
        safe
    }
}

/// An exclusive lock on a unit of work (a model, a robot log), held until dropped: the one writer
/// of that unit among every process sharing the output folder. It is an advisory lock on
/// `<dir>/<name>.lock` (`flock`, which Linux also honours on NFS); the file itself stays, empty.
#[derive(Debug)]
pub struct WorkLock {
    _file: std::fs::File,
}

impl WorkLock {
    /// Take the lock `name` under `dir`, calling `waiting` once first if another process holds it.
    pub fn acquire(dir: &Path, name: &str, waiting: &mut dyn FnMut()) -> std::io::Result<WorkLock> {
        std::fs::create_dir_all(dir)?;
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(dir.join(format!("{name}.lock")))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                waiting();
                file.lock()?;
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(e),
        }
        Ok(WorkLock { _file: file })
    }

    /// Take the lock `name` under `dir` if no other process holds it; `None` if one does.
    pub fn try_acquire(dir: &Path, name: &str) -> std::io::Result<Option<WorkLock>> {
        std::fs::create_dir_all(dir)?;
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(dir.join(format!("{name}.lock")))?;
        match file.try_lock() {
            Ok(()) => Ok(Some(WorkLock { _file: file })),
            Err(std::fs::TryLockError::WouldBlock) => Ok(None),
            Err(std::fs::TryLockError::Error(e)) => Err(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_units_temporaries_go_with_its_lock_holder_and_nothing_else_does() {
        let dir = std::env::temp_dir().join(format!("ecnp-unit-temps-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Live or not, on this machine or not: every temporary of `abc` goes, nothing else does.
        let mine = format!(".abc.{}.tmp.{}", 0, std::process::id());
        for f in [
            mine.as_str(),
            ".abc.json.3.tmp.1",
            ".abcd.tmp.1",
            ".xyz.tmp.1",
            "abc.json",
        ] {
            std::fs::write(dir.join(f), b"x").unwrap();
        }
        std::fs::create_dir_all(dir.join(".abc.tmp.7")).unwrap();
        std::fs::create_dir_all(dir.join(".abc.partial")).unwrap();
        remove_temporaries_of(&dir, "abc");
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(
            left,
            vec![".abc.partial", ".abcd.tmp.1", ".xyz.tmp.1", "abc.json"]
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_non_finite_setting_is_found_wherever_it_is_nested() {
        #[derive(serde::Serialize)]
        struct Inner {
            speed: f64,
            at: [f64; 2],
        }
        #[derive(serde::Serialize)]
        struct Outer {
            name: String,
            inner: Inner,
            none: Option<f64>,
        }
        let ok = Outer {
            name: "x".into(),
            inner: Inner {
                speed: 1.0,
                at: [0.0, 2.0],
            },
            none: None,
        };
        assert_eq!(first_non_finite(&ok), None);
        let bad = Outer {
            inner: Inner {
                speed: 1.0,
                at: [0.0, f64::NAN],
            },
            ..ok
        };
        let (path, v) = first_non_finite(&bad).unwrap();
        assert!(path == "inner.at[1]" && v.is_nan(), "{path} {v}");
        let inf = Outer {
            name: "y".into(),
            inner: Inner {
                speed: f64::NEG_INFINITY,
                at: [0.0, 0.0],
            },
            none: Some(1.0),
        };
        assert_eq!(
            first_non_finite(&inf),
            Some(("inner.speed".to_string(), f64::NEG_INFINITY))
        );
    }

    #[test]
    fn stale_temporaries_go_and_live_ones_stay() {
        let dir = std::env::temp_dir().join(format!("ecnp-stale-{}", std::process::id()));
        std::fs::create_dir_all(dir.join(".model.tmp.999999999")).unwrap();
        for f in [
            ".figure1.tmp.999999999.png",
            ".exp1.json.3.tmp.999999999",
            "kept.json",
        ] {
            std::fs::write(dir.join(f), b"x").unwrap();
        }
        let mine = format!(".exp2.json.0.tmp.{}", std::process::id());
        std::fs::write(dir.join(&mine), b"x").unwrap();
        remove_stale_temporaries(&dir);
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, [mine, "kept.json".to_string()]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn csv_text_is_quoted_and_formula_safe() {
        assert_eq!(csv_text("exp1"), "exp1");
        assert_eq!(csv_text("a,b"), "\"a,b\"");
        assert_eq!(csv_text("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(csv_text("=HYPERLINK(1)"), "'=HYPERLINK(1)");
        assert_eq!(csv_text("-1,2"), "\"'-1,2\"");
    }

    #[test]
    fn a_work_lock_has_one_holder_at_a_time() {
        let dir = std::env::temp_dir().join(format!("ecnp-lock-{}", std::process::id()));
        let first = WorkLock::acquire(&dir, "m", &mut || panic!("free")).unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        let d = dir.clone();
        let waiter = std::thread::spawn(move || {
            let mut waited = false;
            let _second = WorkLock::acquire(&d, "m", &mut || waited = true).unwrap();
            tx.send(waited).unwrap();
        });
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(rx.try_recv().is_err(), "the second holder must wait");
        drop(first);
        assert!(rx.recv().unwrap(), "and it was told it waited");
        waiter.join().unwrap();
        assert!(check_name("name", "exp5_attempts-1").is_ok());
        for bad in ["../../pwned", "Exp1", "", "a/b", "x.y"] {
            assert!(
                check_name("name", bad)
                    .unwrap_err()
                    .to_string()
                    .contains("a-z, 0-9, _ and -"),
                "{bad}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn replaces_whole_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("ecnp-io-{}", std::process::id()));
        let p = dir.join("sub/x.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1);
        std::fs::remove_dir_all(dir).unwrap();
    }
}
