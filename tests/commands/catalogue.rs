//! The bad-input catalogue: every entry is a file or an argument a user may give, and the
//! exact message and exit status they get. Each entry runs the real binary in a fresh folder
//! and checks that
//! - the exit status and the whole of stderr are exactly as catalogued (`{dir}` stands for the
//!   entry's folder), so a changed message is a deliberate change of this file;
//! - nothing panicked, and the folder holds exactly the files it should afterwards: the
//!   inputs, unchanged, plus the outputs of an entry that succeeds, never a partial or
//!   temporary file.
//!
//! `CATALOGUE_PRINT=1 cargo test --test catalogue -- --nocapture` prints what every entry
//! really gives, to review a new entry's message before freezing it here.
use std::ffi::{OsStr, OsString};
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::path::{Path, PathBuf};
use std::process::Command;

/// One catalogue entry.
struct Case {
    name: &'static str,
    /// Files created in the entry's folder before the run (name as raw bytes, content).
    files: Vec<(Vec<u8>, Vec<u8>)>,
    /// Arguments; `{dir}` is replaced by the entry's folder.
    args: Vec<Vec<u8>>,
    /// Exit status.
    code: i32,
    /// The whole of stderr, exactly (after `{dir}` substitution).
    stderr: String,
    /// Files (besides the inputs) that must exist afterwards.
    outputs: Vec<Vec<u8>>,
    /// Environment variables set for the run.
    env: Vec<(&'static str, &'static str)>,
    /// A line stdout must hold ("" = anything).
    stdout: &'static str,
}

use crate::common;

fn vol(x: usize, y: usize, z: usize, version: u32, body: &[u8]) -> Vec<u8> {
    common::vol_file([x, y, z], 1, version, body)
}

fn longvol(x: usize, y: usize, z: usize, body: &[u8]) -> Vec<u8> {
    common::vol_file([x, y, z], 8, 2, body)
}

fn zlib(data: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(data).unwrap();
    e.finish().unwrap()
}

/// A 4³ ball-ish object: the 8 inner voxels and their face neighbours.
fn small_object() -> Vec<u8> {
    (0..64)
        .map(|i| {
            let (x, y, z) = (i % 4, i / 4 % 4, i / 16);
            let inner = |c: usize| (1..=2).contains(&c);
            let n = [x, y, z].iter().filter(|&&c| inner(c)).count();
            if n >= 2 {
                255
            } else {
                0
            }
        })
        .collect()
}

const CUBE_V: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n";

fn b(s: &str) -> Vec<u8> {
    s.as_bytes().to_vec()
}

/// `build IN -o {dir}/tree.json --backend cpu`, the usual shape of an entry.
fn build_args(input: &str, extra: &[&str]) -> Vec<Vec<u8>> {
    let mut a = vec![
        b("build"),
        b(&format!("{{dir}}/{input}")),
        b("-o"),
        b("{dir}/tree.json"),
        b("--backend"),
        b("cpu"),
    ];
    a.extend(extra.iter().map(|s| b(s)));
    a
}

fn err(code: i32, msg: &str) -> (i32, String) {
    (code, format!("hdma: error: {msg}\n"))
}

/// An entry that runs `hdma build` on one file.
fn bad_file(name: &'static str, file: &str, bytes: Vec<u8>, extra: &[&str], msg: &str) -> Case {
    let (code, stderr) = err(2, msg);
    Case {
        name,
        files: vec![(b(file), bytes)],
        args: build_args(file, extra),
        code,
        stderr,
        outputs: vec![],
        env: vec![],
        stdout: "",
    }
}

/// An entry given as plain strings: `files` (name, content), `args` (`{dir}` allowed), the
/// exit status, the message after `hdma: error: ` ("" = stderr empty), the outputs and a line
/// of stdout.
fn run_case(
    name: &'static str,
    files: Vec<(&str, Vec<u8>)>,
    args: &[&str],
    code: i32,
    msg: &str,
    outputs: &[&str],
    stdout: &'static str,
) -> Case {
    Case {
        name,
        files: files.into_iter().map(|(n, c)| (b(n), c)).collect(),
        args: args.iter().map(|a| b(a)).collect(),
        code,
        stderr: if msg.is_empty() {
            String::new()
        } else {
            format!("hdma: error: {msg}\n")
        },
        outputs: outputs.iter().map(|o| b(o)).collect(),
        env: vec![],
        stdout,
    }
}

/// Issue 13's entries: batches (identity, names, arguments), special files, budgeted reads,
/// arguments checked before any work.
fn trust_entries(obj: &[u8]) -> Vec<Case> {
    let cube = format!(
        "{CUBE_V}f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n"
    );
    let batch = |extra: &[&'static str]| -> Vec<&'static str> {
        let mut a = vec![
            "batch",
            "shape:ball:8",
            "--out-dir",
            "{dir}/o",
            "--backend",
            "cpu",
        ];
        a.extend_from_slice(extra);
        a
    };
    let mut v = vec![
        // ---- batch arguments, before any work (no out-dir is created)
        run_case(
            "batch --jobs 2^64-1",
            vec![],
            &batch(&["--jobs", "18446744073709551615"]),
            2,
            "--jobs 18446744073709551615: give 1 to 64 inputs to read ahead",
            &[],
            "",
        ),
        run_case(
            "batch --jobs 0",
            vec![],
            &batch(&["--jobs", "0"]),
            2,
            "--jobs 0: give 1 to 64 inputs to read ahead",
            &[],
            "",
        ),
        run_case(
            "batch --factor 1 before any input is read",
            vec![],
            &batch(&["--factor", "1"]),
            2,
            "invalid argument: factor 1: the pyramid needs a factor of at least 2",
            &[],
            "",
        ),
        run_case(
            "batch --branch 1 before any input is read",
            vec![],
            &batch(&["--branch", "1"]),
            2,
            "invalid argument: --branch 1: a level needs at least 2 children per sphere",
            &[],
            "",
        ),
        run_case(
            "batch --max-spheres 0 before any input is read",
            vec![],
            &batch(&["--max-spheres", "0"]),
            2,
            "invalid argument: --max-spheres 0: a level needs at least one sphere",
            &[],
            "",
        ),
        run_case(
            "batch out-dir is a file",
            vec![("o", b("not a folder"))],
            &batch(&[]),
            2,
            "--out-dir {dir}/o: it exists and is not a folder",
            &[],
            "",
        ),
        run_case(
            "batch: a volume and a robot that would write one file",
            vec![("y.vol", vol(4, 4, 4, 2, obj)), ("y.json.urdf", b("<robot/>"))],
            &["batch", "{dir}/y.vol", "{dir}/y.json.urdf", "--out-dir", "{dir}/o", "--backend", "cpu"],
            2,
            "invalid argument: inputs {dir}/y.vol and {dir}/y.json.urdf would both write y.json; rename one or give them different --out-dir folders",
            &[],
            "",
        ),
        run_case(
            "batch: a tree and another input's flat export that would be one file",
            vec![("a.vol", vol(4, 4, 4, 2, obj)), ("a.flat.vol", vol(4, 4, 4, 2, obj))],
            &["batch", "{dir}/a.vol", "{dir}/a.flat.vol", "--out-dir", "{dir}/o", "--format", "flat", "--backend", "cpu"],
            2,
            "invalid argument: inputs {dir}/a.flat.vol and {dir}/a.vol would both write a.flat.json; rename one or give them different --out-dir folders",
            &[],
            "",
        ),
        run_case(
            "batch manifest that is a character device",
            vec![],
            &["batch", "/dev/zero", "--out-dir", "{dir}/o", "--backend", "cpu"],
            2,
            "/dev/zero: not a volume and not a text manifest: not a regular file (a character device)",
            &[],
            "",
        ),
        // ---- special outputs: written through, never replaced
        run_case(
            "build -o /dev/null writes through",
            vec![],
            &["build", "--shape", "ball:8", "-o", "/dev/null", "--backend", "cpu"],
            0,
            "",
            &[],
            "wrote /dev/null",
        ),
        run_case(
            "build -o /dev/null --force writes through",
            vec![],
            &["build", "--shape", "ball:8", "-o", "/dev/null", "--force", "--backend", "cpu"],
            0,
            "",
            &[],
            "wrote /dev/null",
        ),
        run_case(
            "edt -o /dev/null writes through",
            vec![],
            &["edt", "--shape", "ball:8", "-o", "/dev/null", "--backend", "cpu"],
            0,
            "",
            &[],
            "",
        ),
        run_case(
            "rdma -o /dev/null --force writes through",
            vec![],
            &["rdma", "--shape", "ball:8", "-o", "/dev/null", "--force", "--backend", "cpu"],
            0,
            "",
            &[],
            "",
        ),
        run_case(
            "-o dir/ (an existing folder)",
            vec![("sub/keep", b("x"))],
            &["build", "--shape", "ball:8", "-o", "{dir}/sub/", "--backend", "cpu"],
            2,
            "{dir}/sub/: cannot write the output: it is a folder",
            &[],
            "",
        ),
        run_case(
            "-o new/ (a folder that does not exist)",
            vec![],
            &["build", "--shape", "ball:8", "-o", "{dir}/new/", "--backend", "cpu"],
            2,
            "{dir}/new/: cannot write the output: it ends in '/', which names a folder, not a file",
            &[],
            "",
        ),
        // ---- special and padded inputs: refused before reading
        run_case(
            "a device named as input",
            vec![],
            &["build", "/dev/zero", "-o", "{dir}/t.json", "--backend", "cpu"],
            2,
            "/dev/zero: no file extension: supported formats are .vol, .longvol, .pgm3d, .pgm, .raw",
            &[],
            "",
        ),
        bad_file(
            "vol 8³ header padded by 1 MiB (only the header is read)",
            "pad.vol",
            vol(8, 8, 8, 2, &vec![1; 512 + (1 << 20)]),
            &[],
            "{dir}/pad.vol: expected 512 bytes of voxel data, found 1049088",
        ),
        bad_file(
            "longvol padded",
            "pad.longvol",
            longvol(2, 2, 2, &vec![0; 64 + 1000]),
            &[],
            "{dir}/pad.longvol: expected 64 bytes of voxel data, found 1064",
        ),
        bad_file(
            "longvol truncated",
            "short.longvol",
            longvol(2, 2, 2, &[0; 60]),
            &[],
            "{dir}/short.longvol: expected 64 bytes of voxel data, found 60",
        ),
        bad_file(
            "mesh --resolution beyond the memory limit",
            "cube.obj",
            b(&cube),
            &["--resolution", "1000"],
            "{dir}/cube.obj: not enough memory: voxelizing at 1002x1002x1002 voxels needs about 959.4 MiB of host memory; 100.0 MiB is the limit HDMA_MEMORY_LIMIT=100M",
        ),
        // ---- messages that name the real problem
        bad_file(
            "vol header with a UTF-8 byte-order mark",
            "bom.vol",
            [b"\xef\xbb\xbf".to_vec(), vol(4, 4, 4, 2, obj)].concat(),
            &[],
            "{dir}/bom.vol: the header starts with a UTF-8 byte-order mark (EF BB BF): save it without one",
        ),
        bad_file(
            "vol header value with a NUL byte",
            "nul.vol",
            [b"X: 4\0\nY: 4\nZ: 4\nVersion: 2\n.\n".to_vec(), obj.to_vec()].concat(),
            &[],
            "{dir}/nul.vol: header line 1 holds a NUL byte (at column 5)",
        ),
        bad_file(
            "pgm3d with a UTF-8 byte-order mark",
            "bom.pgm3d",
            b("\u{feff}P2-3D\n2 2 2\n1\n1 1 1 1 1 1 1 1\n"),
            &[],
            "{dir}/bom.pgm3d: the file starts with a UTF-8 byte-order mark (EF BB BF) before P2-3D or P3D: save it without one",
        ),
        {
            let mut c = run_case(
                "unknown WGPU_BACKEND",
                vec![],
                &["build", "--shape", "ball:8", "--backend", "cpu"],
                2,
                "WGPU_BACKEND=\"vulcan\": unknown backend \"vulcan\" (hdma's GPU path is built for vulkan; set WGPU_BACKEND=vulkan or unset it)",
                &[],
                "",
            );
            c.env = vec![("WGPU_BACKEND", "vulcan")];
            c
        },
        // ---- arguments checked before any work
        bad_file(
            "build --branch 0 before the read",
            "f.vol",
            vol(4, 4, 4, 2, obj),
            &["--branch", "0"],
            "invalid argument: --branch 0: a level needs at least 2 children per sphere",
        ),
        bad_file(
            "build --branch with a paper tree (its levels follow the pyramid)",
            "f.vol",
            vol(4, 4, 4, 2, obj),
            &["--branch", "4", "--algorithm", "extended"],
            "invalid argument: --branch 4 applies to the tight tree: the extended tree's levels follow the pyramid (--factor)",
        ),
        bad_file(
            "build --max-spheres 0 before the read",
            "f.vol",
            vol(4, 4, 4, 2, obj),
            &["--max-spheres", "0"],
            "invalid argument: --max-spheres 0: a level needs at least one sphere",
        ),
        bad_file(
            "voxel size too small for world radii",
            "f.vol",
            vol(4, 4, 4, 2, obj),
            &["--voxel-size", "1e-320"],
            "invalid argument: voxel size 1e-320: too small to give finite, non-zero world radii",
        ),
        bad_file(
            "world coordinates that overflow",
            "f.vol",
            vol(4, 4, 4, 2, obj),
            &["--origin", "1e308,0,0", "--voxel-size", "1e308"],
            "invalid argument: origin [1e308, 0.0, 0.0] and voxel size 1e308: the world coordinates of a [4, 4, 4] grid overflow (not finite)",
        ),
    ];
    // The mesh entry runs under a memory limit.
    for c in &mut v {
        if c.name.starts_with("mesh --resolution") {
            c.env = vec![("HDMA_MEMORY_LIMIT", "100M")];
        }
    }
    v
}

fn catalogue() -> Vec<Case> {
    let obj = small_object();
    let tree_of_ball = {
        // A real tree, for the entries that feed a tree to `verify`.
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("t.json");
        let o = Command::new(env!("CARGO_BIN_EXE_hdma"))
            .args(["build", "--shape", "ball:8", "--backend", "cpu", "-o"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success());
        std::fs::read(&out).unwrap()
    };
    let nonutf8 = b"caf\xe9.vol".to_vec();
    vec![
        // ---- .vol headers and bodies
        bad_file(
            "vol truncated body",
            "truncated.vol",
            vol(4, 4, 4, 2, &obj[..40]),
            &[],
            "{dir}/truncated.vol: expected 64 bytes of voxel data, found 40",
        ),
        bad_file(
            "vol header lies: more data than it says",
            "long.vol",
            vol(4, 4, 2, 2, &obj),
            &[],
            "{dir}/long.vol: expected 32 bytes of voxel data, found 64",
        ),
        bad_file(
            "vol dims whose product overflows",
            "overflow.vol",
            vol(1 << 40, 1 << 40, 1 << 40, 2, &obj),
            &[],
            "{dir}/overflow.vol: invalid dimensions [1099511627776, 1099511627776, 1099511627776]: axis of 1099511627776 voxels exceeds the supported maximum 4096",
        ),
        bad_file(
            "vol dims beyond the axis limit",
            "wide.vol",
            vol(5000, 2, 2, 2, &[0; 20000]),
            &[],
            "{dir}/wide.vol: invalid dimensions [5000, 2, 2]: axis of 5000 voxels exceeds the supported maximum 4096",
        ),
        bad_file(
            "vol zero dim",
            "zero.vol",
            vol(4, 0, 4, 2, &[]),
            &[],
            "{dir}/zero.vol: invalid dimensions [4, 0, 4]: every axis needs at least one voxel",
        ),
        bad_file(
            "vol unsupported version",
            "v4.vol",
            vol(4, 4, 4, 4, &obj),
            &[],
            "{dir}/v4.vol: unsupported Version 4 (supported: 2, 3)",
        ),
        bad_file(
            "vol v3 corrupt zlib stream",
            "corrupt.vol",
            vol(4, 4, 4, 3, &{
                let mut z = zlib(&obj);
                let n = z.len();
                z[n / 2] ^= 0x5a;
                z[n - 1] ^= 0xff;
                z
            }),
            &[],
            "{dir}/corrupt.vol: corrupt zlib stream: corrupt deflate stream",
        ),
        bad_file(
            "vol v3 stream of the wrong size",
            "short3.vol",
            vol(4, 4, 4, 3, &zlib(&obj[..60])),
            &[],
            "{dir}/short3.vol: expected 64 bytes of voxel data, the zlib stream holds only 60",
        ),
        bad_file(
            "vol without a header",
            "text.vol",
            b("hello world\n"),
            &[],
            "{dir}/text.vol: header line 1 'hello world' is not 'Key: value'",
        ),
        bad_file(
            "vol non-numeric extent",
            "x.vol",
            b("X: four\nY: 4\nZ: 4\nVersion: 2\n.\n"),
            &[],
            "{dir}/x.vol: header key X: 'four' is not a non-negative integer",
        ),
        bad_file(
            "empty file",
            "empty.vol",
            vec![],
            &[],
            "{dir}/empty.vol: the file is empty",
        ),
        // ---- other volume formats
        bad_file(
            "longvol truncated",
            "t.longvol",
            longvol(2, 2, 2, &[0; 60]),
            &[],
            "{dir}/t.longvol: expected 64 bytes of voxel data, found 60",
        ),
        bad_file(
            "pgm3d bad magic",
            "m.pgm3d",
            b("P9-3D\n2 2 2\n255\n0 0 0 0 0 0 0 0\n"),
            &[],
            "{dir}/m.pgm3d: unknown magic 'P9-3D' (expected P2-3D or P3D)",
        ),
        bad_file(
            "pgm3d value above maxval",
            "v.pgm3d",
            b("P2-3D\n2 2 2\n10\n0 0 0 0 0 0 0 11\n"),
            &[],
            "{dir}/v.pgm3d: value 11 exceeds maxval 10 (voxel 7)",
        ),
        bad_file(
            "pgm3d too few values",
            "few.pgm3d",
            b("P2-3D\n2 2 2\n255\n0 0 0\n"),
            &[],
            "{dir}/few.pgm3d: expected 8 values, but only 7 bytes of data follow the header",
        ),
        bad_file(
            "pgm maxval zero",
            "z.pgm",
            b("P5\n2 2\n0\n\0\0\0\0"),
            &[],
            "{dir}/z.pgm: maxval 0 is out of range (1 to 65535)",
        ),
        bad_file(
            "raw without --raw-dims",
            "a.raw",
            vec![0; 64],
            &[],
            "invalid argument: {dir}/a.raw: a .raw file has no header; give its dimensions (e.g. --raw-dims 64,64,64 --raw-bytes 1)",
        ),
        bad_file(
            "raw of the wrong size",
            "b.raw",
            vec![0; 63],
            &["--raw-dims", "4,4,4", "--raw-bytes", "1"],
            "{dir}/b.raw: expected 64 bytes of voxel data, found 63",
        ),
        bad_file(
            "raw with 3 bytes per voxel",
            "c.raw",
            vec![0; 192],
            &["--raw-dims", "4,4,4", "--raw-bytes", "3"],
            "invalid argument: {dir}/c.raw: raw voxels of 3 bytes are not supported (1, 2, 4 or 8)",
        ),
        bad_file(
            "unknown extension",
            "object.nii",
            vec![0; 16],
            &[],
            "{dir}/object.nii: unknown extension '.nii': supported formats are .vol, .longvol, .pgm3d, .pgm, .raw",
        ),
        Case {
            name: "input file does not exist",
            files: vec![],
            args: build_args("missing.vol", &[]),
            code: 2,
            stderr: "hdma: error: {dir}/missing.vol: No such file or directory (os error 2)\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "input is a folder",
            files: vec![(b("sub.vol/x"), vec![])],
            args: build_args("sub.vol", &[]),
            code: 2,
            stderr: "hdma: error: {dir}/sub.vol: not a regular file (a folder)\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        // ---- objects the algorithm cannot take
        bad_file(
            "threshold above every value",
            "t.vol",
            vol(4, 4, 4, 2, &obj),
            &["--threshold", "255"],
            "{dir}/t.vol: empty object: no voxel value is above the threshold 255 (the largest value is 255; foreground = value > --threshold)",
        ),
        bad_file(
            "all background",
            "bg.vol",
            vol(4, 4, 4, 2, &[0; 64]),
            &[],
            "{dir}/bg.vol: empty object: no voxel value is above the threshold 0 (the largest value is 0; foreground = value > --threshold)",
        ),
        bad_file(
            "all foreground in ignore mode",
            "fg.vol",
            vol(4, 4, 4, 2, &[255; 64]),
            &["--border", "ignore"],
            "{dir}/fg.vol: the object fills the whole grid: border mode 'ignore' has no background voxel, so the distance transform is infinite (use --border background)",
        ),
        Case {
            name: "all foreground in background mode builds",
            files: vec![(b("fg.vol"), vol(4, 4, 4, 2, &[255; 64]))],
            args: build_args("fg.vol", &[]),
            code: 0,
            stderr: String::new(),
            outputs: vec![b("tree.json")],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "one voxel on 1-voxel axes builds",
            files: vec![(b("one.vol"), vol(1, 1, 1, 2, &[255]))],
            args: build_args("one.vol", &[]),
            code: 0,
            stderr: String::new(),
            outputs: vec![b("tree.json")],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "a line of voxels on two 1-voxel axes builds",
            files: vec![(b("line.vol"), vol(7, 1, 1, 2, &[0, 255, 255, 255, 255, 255, 0]))],
            args: build_args("line.vol", &[]),
            code: 0,
            stderr: String::new(),
            outputs: vec![b("tree.json")],
            env: vec![],
            stdout: "",
        },
        bad_file(
            "factor 0",
            "f.vol",
            vol(4, 4, 4, 2, &obj),
            &["--factor", "0"],
            "invalid argument: factor 0: the pyramid needs a factor of at least 2",
        ),
        bad_file(
            "factor 1",
            "f.vol",
            vol(4, 4, 4, 2, &obj),
            &["--factor", "1"],
            "invalid argument: factor 1: the pyramid needs a factor of at least 2",
        ),
        bad_file(
            "DAG of an extended tree",
            "f.vol",
            vol(4, 4, 4, 2, &obj),
            &["--dag"],
            "{dir}/f.vol: invalid argument: the Sphere-DAG is defined on the reversible pyramid: use --algorithm reversible with --dag",
        ),
        // ---- paths
        Case {
            name: "non-UTF-8 path of a broken file",
            files: vec![(nonutf8.clone(), b("X: 2\n"))],
            args: vec![
                b("build"),
                [b"{dir}/".as_slice(), &nonutf8].concat(),
                b("--backend"),
                b("cpu"),
            ],
            code: 2,
            stderr: "hdma: error: {dir}/caf\u{fffd}.vol: header has no end line '.' before the end of the file\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "non-UTF-8 input and output paths build",
            files: vec![(nonutf8.clone(), vol(4, 4, 4, 2, &obj))],
            args: vec![
                b("build"),
                [b"{dir}/".as_slice(), &nonutf8].concat(),
                b("-o"),
                b"{dir}/arbre-\xe9.json".to_vec(),
                b("--backend"),
                b("cpu"),
            ],
            code: 0,
            stderr: String::new(),
            outputs: vec![b"arbre-\xe9.json".to_vec()],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "output folder does not exist",
            files: vec![(b("in.vol"), vol(4, 4, 4, 2, &obj))],
            args: vec![
                b("build"),
                b("{dir}/in.vol"),
                b("-o"),
                b("{dir}/nowhere/tree.json"),
                b("--backend"),
                b("cpu"),
            ],
            code: 2,
            stderr: "hdma: error: {dir}/nowhere/tree.json: cannot write the output: the folder {dir}/nowhere does not exist\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "output folder is a file",
            files: vec![(b("in.vol"), vol(4, 4, 4, 2, &obj))],
            args: vec![
                b("build"),
                b("{dir}/in.vol"),
                b("-o"),
                b("{dir}/in.vol/tree.json"),
                b("--backend"),
                b("cpu"),
            ],
            code: 2,
            stderr: "hdma: error: {dir}/in.vol/tree.json: cannot write the output: {dir}/in.vol is not a folder\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "output path equal to the input path",
            files: vec![(b("in.vol"), vol(4, 4, 4, 2, &obj))],
            args: vec![
                b("build"),
                b("{dir}/in.vol"),
                b("-o"),
                b("{dir}/./in.vol"),
                b("--force"),
                b("--backend"),
                b("cpu"),
            ],
            code: 2,
            stderr: "hdma: error: {dir}/./in.vol: the output would overwrite the input; choose another --out\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "output path is a folder",
            files: vec![(b("in.vol"), vol(4, 4, 4, 2, &obj)), (b("out/x"), vec![])],
            args: vec![
                b("build"),
                b("{dir}/in.vol"),
                b("-o"),
                b("{dir}/out"),
                b("--force"),
                b("--backend"),
                b("cpu"),
            ],
            code: 2,
            stderr: "hdma: error: {dir}/out: cannot write the output: it is a folder\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "edt of an all-background volume writes zeros",
            files: vec![(b("bg.vol"), vol(2, 2, 2, 2, &[0; 8]))],
            args: vec![
                b("edt"),
                b("{dir}/bg.vol"),
                b("-o"),
                b("{dir}/dt.u32"),
                b("--backend"),
                b("cpu"),
            ],
            code: 0,
            stderr: String::new(),
            outputs: vec![b("dt.u32")],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "output exists, no --force",
            files: vec![
                (b("in.vol"), vol(4, 4, 4, 2, &obj)),
                (b("tree.json"), b("mine")),
            ],
            args: build_args("in.vol", &[]),
            code: 2,
            stderr: "hdma: error: {dir}/tree.json: file exists (use --force to overwrite)\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        // ---- meshes
        bad_file(
            "obj face index out of range",
            "i.obj",
            b(&format!("{CUBE_V}f 1 2 9\n")),
            &[],
            "{dir}/i.obj: line 9: vertex index 8 out of range (the mesh has 8 vertices)",
        ),
        bad_file(
            "obj without faces",
            "nf.obj",
            b(CUBE_V),
            &[],
            "{dir}/nf.obj: the mesh has no faces",
        ),
        bad_file(
            "obj with a NaN vertex",
            "nan.obj",
            b("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n"),
            &[],
            "{dir}/nan.obj: line 3: 'nan' is not a finite number",
        ),
        bad_file(
            "binary stl truncated",
            "t.stl",
            {
                let mut s = vec![0u8; 80];
                s.extend_from_slice(&12u32.to_le_bytes());
                s.extend_from_slice(&[0; 100]);
                s
            },
            &[],
            "{dir}/t.stl: neither binary STL (size is not 84 + 50·triangles) nor ASCII STL (no 'solid')",
        ),
        bad_file(
            "ply with an unknown format",
            "f.ply",
            b("ply\nformat binary_middle_endian 1.0\nelement vertex 0\nend_header\n"),
            &[],
            "{dir}/f.ply: format 'binary_middle_endian' not supported (ascii and binary_little_endian are)",
        ),
        bad_file(
            "off with a non-numeric count",
            "c.off",
            b("OFF\neight 12 0\n"),
            &[],
            "{dir}/c.off: counts 'eight 12 0': expected 'nv nf ne'",
        ),
        bad_file(
            "mesh at resolution 0",
            "cube.obj",
            b(&format!("{CUBE_V}f 1 2 3\nf 1 3 4\n")),
            &["--resolution", "0"],
            "{dir}/cube.obj: --resolution 0: expected at least 1 voxel",
        ),
        bad_file(
            "negative voxel size",
            "cube.obj",
            b(&format!("{CUBE_V}f 1 2 3\nf 1 3 4\n")),
            &["--voxel-size", "-1"],
            "{dir}/cube.obj: --voxel-size -1: expected a positive number",
        ),
        // ---- trees given to verify
        Case {
            name: "verify: tree file is not JSON",
            files: vec![(b("t.json"), b("{\"format\": "))],
            args: vec![
                b("verify"),
                b("{dir}/t.json"),
                b("--shape"),
                b("ball:8"),
                b("--backend"),
                b("cpu"),
            ],
            code: 2,
            stderr: "hdma: error: {dir}/t.json: not a sphere-tree file: EOF while parsing a value at line 1 column 11\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "verify: tree of another grid",
            files: vec![(b("t.json"), tree_of_ball.clone())],
            args: vec![
                b("verify"),
                b("{dir}/t.json"),
                b("--shape"),
                b("ball:10"),
            ],
            code: 1,
            stderr: "".into(),
            outputs: vec![],
            env: vec![],
            stdout: "problem: tree is for a grid of [8, 8, 8], input is [10, 10, 10]",
        },
        Case {
            name: "verify: a JSON file that is no sphere-tree",
            files: vec![(
                b("t.json"),
                String::from_utf8(tree_of_ball.clone())
                    .unwrap()
                    .replacen("hdma-sphere-tree", "other-tree", 1)
                    .into_bytes(),
            )],
            args: vec![
                b("verify"),
                b("{dir}/t.json"),
                b("--shape"),
                b("ball:8"),
            ],
            code: 2,
            stderr: "hdma: error: {dir}/t.json: format 'other-tree' is not hdma-sphere-tree\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        // ---- arguments
        Case {
            name: "unknown shape",
            files: vec![],
            args: vec![b("build"), b("--shape"), b("cube:8"), b("--backend"), b("cpu")],
            code: 2,
            stderr: "hdma: error: invalid argument: shape 'cube:8': unknown shape 'cube' (shapes: ball, ellipsoid, torus, box, balls, disk, ring; spec NAME:SIZE with SIZE = N, AxB or AxBxC, e.g. ball:64, disk:128x96, balls:64:7)\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "input and --shape together",
            files: vec![(b("in.vol"), vol(4, 4, 4, 2, &obj))],
            args: vec![b("build"), b("{dir}/in.vol"), b("--shape"), b("ball:8")],
            code: 2,
            stderr: "error: the argument '[INPUT]' cannot be used with '--shape <SHAPE>'\n\nUsage: hdma build <INPUT>\n\nFor more information, try '--help'.\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "grid beyond the voxel count limit",
            files: vec![(b("big.vol"), vol(4096, 4096, 4096, 3, &zlib(&[0; 16])))],
            args: build_args("big.vol", &[]),
            code: 2,
            stderr: "hdma: error: {dir}/big.vol: invalid dimensions [4096, 4096, 4096]: 68719476736 voxels exceed the supported maximum 4294967294\n".into(),
            outputs: vec![],
            env: vec![],
            stdout: "",
        },
        Case {
            name: "zlib stream announcing more than the memory limit",
            files: vec![(b("z.vol"), vol(256, 256, 256, 3, &zlib(&vec![0; 1 << 24])))],
            args: build_args("z.vol", &[]),
            code: 2,
            stderr: "hdma: error: not enough memory: reading {dir}/z.vol needs about 16.0 MiB of host memory; 8.0 MiB is the limit HDMA_MEMORY_LIMIT=8M\n".into(),
            outputs: vec![],
            env: vec![("HDMA_MEMORY_LIMIT", "8M")],
            stdout: "",
        },
        Case {
            name: "build larger than the memory limit",
            files: vec![(b("in.vol"), vol(64, 64, 64, 2, &vec![255; 1 << 18]))],
            args: build_args("in.vol", &[]),
            code: 2,
            stderr: "hdma: error: {dir}/in.vol: not enough memory: a build of 64×64×64 voxels on the cpu backend (24 B/voxel) needs about 6.0 MiB of host memory; 3.0 MiB is the limit HDMA_MEMORY_LIMIT=3M\n".into(),
            outputs: vec![],
            env: vec![("HDMA_MEMORY_LIMIT", "3M")],
            stdout: "",
        },
        Case {
            name: "unreadable memory limit",
            files: vec![(b("in.vol"), vol(4, 4, 4, 2, &obj))],
            args: build_args("in.vol", &[]),
            code: 2,
            stderr: "hdma: error: invalid argument: HDMA_MEMORY_LIMIT=\"lots\": expected a size in bytes such as 4000000000, 512M or 8G\n".into(),
            outputs: vec![],
            env: vec![("HDMA_MEMORY_LIMIT", "lots")],
            stdout: "",
        },
    ]
    .into_iter()
    .chain(trust_entries(&obj))
    .chain(verify_entries(&tree_of_ball))
    .collect()
}

/// `verify` of a tampered copy of a real tree (ball:8): exit 1, the problem on stdout.
fn verify_entries(tree: &[u8]) -> Vec<Case> {
    let t: serde_json::Value = serde_json::from_slice(tree).unwrap();
    let last = t["levels"].as_array().unwrap().len() - 1;
    let tampered =
        |name: &'static str, edit: &dyn Fn(&mut serde_json::Value), line: String| -> Case {
            let mut t = t.clone();
            edit(&mut t);
            run_case(
                name,
                vec![("t.json", serde_json::to_vec(&t).unwrap())],
                &["verify", "{dir}/t.json", "--shape", "ball:8"],
                1,
                "",
                &[],
                Box::leak(line.into_boxed_str()),
            )
        };
    vec![
        tampered(
            "verify: root 10¹² voxels away",
            &|t| {
                t["levels"][0]["spheres"][0]["center"][0] = 1e12.into();
                t["levels"][0]["spheres"][0]["radius"] = 1.0000000001e12.into();
            },
            "problem: level 0 sphere 0: center[0] = 1000000000000 lies outside the grid's reach [-40, 48]".into(),
        ),
        tampered(
            "verify: leaf r2 near 2^63",
            &|t| t["levels"][last]["spheres"][0]["r2"] = (i64::MAX - 1).into(),
            format!("problem: level {last} sphere 0: r2 9223372036854775806 out of range [0, 1600]"),
        ),
        tampered(
            "verify: leaf radius 0",
            &|t| t["levels"][last]["spheres"][1]["radius"] = 0.0.into(),
            format!("problem: level {last} sphere 1: radius 0 out of range (0, 40]"),
        ),
        tampered(
            "verify: leaf radius that does not match r2",
            &|t| {
                let r = t["levels"][last]["spheres"][1]["radius"].as_f64().unwrap();
                t["levels"][last]["spheres"][1]["radius"] = (r + 0.25).into();
            },
            {
                let s = &t["levels"][last]["spheres"][1];
                let r = s["radius"].as_f64().unwrap();
                format!(
                    "problem: level {last} sphere 1: radius {} does not match r2 {} (its lattice points need radius {r})",
                    r + 0.25,
                    s["r2"]
                )
            },
        ),
        tampered(
            "verify: object_voxels wrong",
            &|t| t["object_voxels"] = 7.into(),
            "problem: object_voxels: the file claims 7, the input has 208".into(),
        ),
        tampered(
            "verify: level scale 0",
            &|t| t["levels"][0]["scale"] = 0.into(),
            "problem: level 0: scale 0 out of range".into(),
        ),
        tampered(
            "verify: factor 0",
            &|t| t["factor"] = 0.into(),
            "problem: factor 0: expected 2 to 16 for this grid".into(),
        ),
        tampered(
            "verify: 200 levels",
            &|t| {
                let l = t["levels"][0].clone();
                t["levels"]
                    .as_array_mut()
                    .unwrap()
                    .extend(std::iter::repeat_n(l, 200));
            },
            format!("problem: {} levels: at most 128 are accepted", last + 201),
        ),
        tampered(
            "verify: a root with a parent",
            &|t| t["levels"][0]["spheres"][0]["parent"] = 0.into(),
            "problem: level 0 sphere 0 has a parent".into(),
        ),
        tampered(
            "verify: error_percent wrong",
            &|t| {
                let e = t["levels"][0]["error_percent"].as_f64().unwrap();
                t["levels"][0]["error_percent"] = (e + 1.0).into();
            },
            {
                let e = t["levels"][0]["error_percent"].as_f64().unwrap();
                format!(
                    "problem: level 0: error_percent: the file claims {}, the spheres give {e}",
                    e + 1.0
                )
            },
        ),
        run_case(
            "verify: the tree is a character device",
            vec![],
            &["verify", "/dev/zero", "--shape", "ball:8"],
            2,
            "/dev/zero: not a regular file (a character device)",
            &[],
            "",
        ),
        run_case(
            "batch manifest naming a character device",
            vec![("m.txt", b("/dev/zero\n"))],
            &["batch", "{dir}/m.txt", "--out-dir", "{dir}/o", "--backend", "cpu"],
            2,
            "/dev/zero: not a volume and not a text manifest: not a regular file (a character device)",
            &[],
            "",
        ),
    ]
}

/// `arg` with every `{dir}` replaced by `dir` (paths may be any bytes).
fn fill(arg: &[u8], dir: &Path) -> OsString {
    let dir = dir.as_os_str().as_bytes();
    let mut out = Vec::new();
    let mut rest = arg;
    while let Some(i) = rest.windows(5).position(|w| w == b"{dir}") {
        out.extend_from_slice(&rest[..i]);
        out.extend_from_slice(dir);
        rest = &rest[i + 5..];
    }
    out.extend_from_slice(rest);
    OsString::from_vec(out)
}

/// Every file under `dir`, relative, sorted, with its content.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    fn walk(base: &Path, p: &Path, out: &mut Vec<(PathBuf, Vec<u8>)>) {
        for e in std::fs::read_dir(p).unwrap() {
            let e = e.unwrap();
            let path = e.path();
            if path.is_dir() {
                walk(base, &path, out);
            } else {
                let rel = path.strip_prefix(base).unwrap().to_path_buf();
                out.push((rel, std::fs::read(&path).unwrap()));
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

#[test]
fn every_catalogued_input_gives_its_catalogued_answer() {
    let print = std::env::var_os("CATALOGUE_PRINT").is_some();
    let cases = catalogue();
    assert!(
        cases.len() >= 25,
        "the catalogue has {} entries",
        cases.len()
    );
    let mut failures = Vec::new();
    for c in &cases {
        let dir = tempfile::tempdir().unwrap();
        for (name, bytes) in &c.files {
            let p = dir.path().join(OsStr::from_bytes(name));
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(&p, bytes).unwrap();
        }
        let before = snapshot(dir.path());
        let args: Vec<OsString> = c.args.iter().map(|a| fill(a, dir.path())).collect();
        let o = Command::new(env!("CARGO_BIN_EXE_hdma"))
            .args(&args)
            .env_remove("HDMA_MEMORY_LIMIT")
            .envs(c.env.iter().copied())
            .output()
            .expect("run hdma");
        let stderr =
            String::from_utf8_lossy(&o.stderr).replace(&*dir.path().to_string_lossy(), "{dir}");
        let code = o.status.code().unwrap_or(-1);
        if print {
            println!("[{}] exit {code}\n{stderr}", c.name);
        }
        let mut problems = Vec::new();
        if stderr.contains("panicked") || o.status.code().is_none() {
            problems.push(format!("crashed: {stderr}"));
        }
        if code != c.code {
            problems.push(format!("exit {code}, catalogued {}", c.code));
        }
        let stdout =
            String::from_utf8_lossy(&o.stdout).replace(&*dir.path().to_string_lossy(), "{dir}");
        if print {
            println!("{stdout}");
        }
        if !c.stdout.is_empty() && !stdout.lines().any(|l| l == c.stdout) {
            problems.push(format!("stdout {stdout:?} lacks the line {:?}", c.stdout));
        }
        if stderr != c.stderr {
            problems.push(format!("stderr {stderr:?}, catalogued {:?}", c.stderr));
        }
        let after = snapshot(dir.path());
        let mut expected: Vec<PathBuf> = before.iter().map(|(p, _)| p.clone()).collect();
        expected.extend(
            c.outputs
                .iter()
                .map(|n| PathBuf::from(OsStr::from_bytes(n))),
        );
        expected.sort();
        let found: Vec<PathBuf> = after.iter().map(|(p, _)| p.clone()).collect();
        if found != expected {
            problems.push(format!("files afterwards {found:?}, expected {expected:?}"));
        }
        for (p, bytes) in &before {
            if after.iter().any(|(q, b2)| q == p && b2 != bytes) {
                problems.push(format!("input {p:?} was changed"));
            }
        }
        if !problems.is_empty() {
            failures.push(format!("[{}] {}", c.name, problems.join("; ")));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} entries differ:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}
