//! Memory limits, checked before the big allocations of a build, so that an input too large
//! for the machine or the device gets an error stating the size it needs instead of an abort
//! by the allocator or the out-of-memory killer halfway through.
use crate::error::{Error, Result};

/// Environment variable that caps the host memory hdma plans with (bytes, or with a suffix
/// K, M, G, T: powers of 1024). Without it the cap is what the system says is available.
pub const MEMORY_ENV: &str = "HDMA_MEMORY_LIMIT";

/// Memory a build needs per finest-level voxel, as measured (BENCHMARKS.md: the peak added by
/// a build, rounded up).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Need {
    /// The backend, as the CLI names it ("cpu", "gpu").
    pub backend: &'static str,
    /// Host bytes per voxel.
    pub host: u64,
    /// Device bytes per voxel (0 for the CPU backend).
    pub device: u64,
}

/// An amount of memory one may use, and where the figure comes from, phrased to follow the
/// amount in a message ("is the limit …", "are available …").
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Budget {
    /// The amount, in bytes.
    pub bytes: u64,
    /// Where the figure comes from, phrased to follow the amount ("are available (MemAvailable)").
    pub source: String,
}

/// The budget `HDMA_MEMORY_LIMIT` sets, if it is set (an empty value counts as unset).
pub fn env_budget() -> Result<Option<Budget>> {
    let Some(v) = std::env::var(MEMORY_ENV)
        .ok()
        .filter(|v| !v.trim().is_empty())
    else {
        return Ok(None);
    };
    let bytes = parse_size(&v).ok_or_else(|| {
        Error::Invalid(format!(
            "{MEMORY_ENV}={v:?}: expected a size in bytes such as 4000000000, 512M or 8G"
        ))
    })?;
    Ok(Some(Budget {
        bytes,
        source: format!("is the limit {MEMORY_ENV}={v}"),
    }))
}

/// Parses `HDMA_MEMORY_LIMIT`-style sizes: `123`, `64K`, `1.5G`, `2GiB`.
pub fn parse_size(s: &str) -> Option<u64> {
    let t = s.trim();
    let t = t
        .strip_suffix("iB")
        .or_else(|| t.strip_suffix("ib"))
        .or_else(|| t.strip_suffix('B'))
        .or_else(|| t.strip_suffix('b'))
        .unwrap_or(t);
    let (num, mult) = match t.chars().last()? {
        'k' | 'K' => (&t[..t.len() - 1], 1u64 << 10),
        'm' | 'M' => (&t[..t.len() - 1], 1 << 20),
        'g' | 'G' => (&t[..t.len() - 1], 1 << 30),
        't' | 'T' => (&t[..t.len() - 1], 1 << 40),
        _ => (t, 1),
    };
    let v: f64 = num.trim().parse().ok()?;
    (v.is_finite() && v >= 0.0).then_some((v * mult as f64) as u64)
}

/// Host memory this process may plan with: `HDMA_MEMORY_LIMIT` when set, else the smaller of
/// the cgroup's remaining memory and the kernel's `MemAvailable`; `None` when nothing says.
pub fn host_budget() -> Result<Option<Budget>> {
    if let Some(b) = env_budget()? {
        return Ok(Some(b));
    }
    let mut best: Option<Budget> = None;
    if let Some(b) = mem_available() {
        best = Some(Budget {
            bytes: b,
            source: "are available (MemAvailable)".into(),
        });
    }
    if let Some(b) = cgroup_free() {
        if best.as_ref().is_none_or(|x| b < x.bytes) {
            best = Some(Budget {
                bytes: b,
                source: "are left under this cgroup's memory.max".into(),
            });
        }
    }
    Ok(best)
}

fn mem_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// What this process's cgroup (v2) and its ancestors still allow: the smallest over them of
/// `memory.max` minus the memory in use that the kernel cannot simply drop (`memory.current`
/// less the inactive page cache of `memory.stat`).
fn cgroup_free() -> Option<u64> {
    let own = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let rel = own.lines().find_map(|l| l.strip_prefix("0::"))?.trim();
    let root = std::path::Path::new("/sys/fs/cgroup");
    let mut dir = root.join(rel.trim_start_matches('/'));
    let read = |p: std::path::PathBuf| std::fs::read_to_string(p).ok();
    let mut best: Option<u64> = None;
    loop {
        if let Some(max) = read(dir.join("memory.max")).and_then(|m| m.trim().parse::<u64>().ok()) {
            // "max" (no limit) does not parse and is skipped.
            let cur: u64 = read(dir.join("memory.current"))
                .and_then(|c| c.trim().parse().ok())
                .unwrap_or(0);
            let cache: u64 = read(dir.join("memory.stat"))
                .and_then(|s| {
                    s.lines()
                        .find_map(|l| l.strip_prefix("inactive_file "))
                        .and_then(|v| v.trim().parse().ok())
                })
                .unwrap_or(0);
            let free = max.saturating_sub(cur.saturating_sub(cache));
            best = Some(best.map_or(free, |b| b.min(free)));
        }
        if dir == root || !dir.pop() || !dir.starts_with(root) {
            break;
        }
    }
    best
}

/// `bytes` as a short human size ("51.5 GiB").
pub fn human(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = bytes as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{bytes} B")
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}

/// Fails with [`Error::Memory`] when `needed` host bytes exceed the host budget; `what` says
/// what needs them (it starts the message: "reading FILE needs about …").
pub fn check_host(what: &str, needed: u64) -> Result<()> {
    if let Some(b) = host_budget()? {
        if needed > b.bytes {
            return Err(Error::Memory(format!(
                "{what} needs about {} of host memory; {} {}",
                human(needed),
                human(b.bytes),
                b.source
            )));
        }
    }
    Ok(())
}

/// Checks a build of `voxels` finest voxels with per-voxel needs `need` against the host
/// budget and, when known, the device's memory (`device` bytes, device-local heap).
pub fn check_build(dims: &[usize], need: Need, device: Option<u64>) -> Result<()> {
    let backend = need.backend;
    let voxels: u64 = dims.iter().map(|&d| d as u64).product();
    let shape: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
    let what = format!(
        "a build of {} voxels on the {backend} backend ({} B/voxel)",
        shape.join("×"),
        need.host
    );
    check_host(&what, voxels.saturating_mul(need.host))?;
    if let (Some(avail), true) = (device, need.device > 0) {
        let needed = voxels.saturating_mul(need.device);
        if needed > avail {
            return Err(Error::Memory(format!(
                "a build of {} voxels needs about {} of device memory ({} B/voxel); the device has {}",
                shape.join("×"),
                human(needed),
                need.device,
                human(avail)
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_binary_suffixes() {
        assert_eq!(parse_size("123"), Some(123));
        assert_eq!(parse_size("64K"), Some(64 << 10));
        assert_eq!(parse_size("1.5G"), Some(3 << 29));
        assert_eq!(parse_size("2GiB"), Some(2 << 30));
        assert_eq!(parse_size(" 8m "), Some(8 << 20));
        assert_eq!(parse_size("1T"), Some(1 << 40));
        for bad in ["", "G", "lots", "-1G", "1X", "nan"] {
            assert_eq!(parse_size(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn human_sizes() {
        assert_eq!(human(512), "512 B");
        assert_eq!(human(3 << 20), "3.0 MiB");
        assert_eq!(human(51 << 30), "51.0 GiB");
    }

    #[test]
    fn a_build_beyond_the_device_memory_is_refused_with_the_size_needed() {
        let need = Need {
            backend: "gpu",
            host: 0,
            device: 32,
        };
        let e = check_build(&[256, 256, 256], need, Some(256 << 20)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "not enough memory: a build of 256×256×256 voxels needs about 512.0 MiB of device memory (32 B/voxel); the device has 256.0 MiB"
        );
        assert!(check_build(&[256, 256, 256], need, Some(1 << 30)).is_ok());
        assert!(check_build(&[256, 256, 256], need, None).is_ok());
    }
}
