//! Volume readers and writers: every sample file, round trips, and a catalogue of malformed
//! inputs that must each give one clear error naming the file.
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use hdma::io::{read_grid, read_image, same_file, write_atomic, write_vol, ReadOptions};
use hdma::shapes::parse_shape;
use hdma::volume::{index, Grid, Values};
use hdma::Error;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data");

fn dgtal(name: &str) -> PathBuf {
    Path::new(DATA).join("dgtal").join(name)
}

fn gallery(name: &str) -> PathBuf {
    Path::new(DATA).join("volgallery").join(name)
}

fn grid(path: &Path) -> Grid {
    read_grid(path, &ReadOptions::default(), 0)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Number of voxels with a nonzero DT² in DGtal's gold output = number of object voxels.
fn gold_object_count(name: &str) -> usize {
    let path = dgtal("gold").join(format!("{name}.sedt.u32.gz"));
    let file = std::fs::File::open(&path).unwrap();
    let mut bytes = Vec::new();
    flate2::read::GzDecoder::new(file)
        .read_to_end(&mut bytes)
        .unwrap();
    bytes
        .chunks_exact(4)
        .filter(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) != 0)
        .count()
}

#[test]
fn dgtal_vol_samples() {
    // (file, dims, object voxels at threshold 0, gold name)
    let cases: &[(&str, [usize; 3], usize, Option<&str>)] = &[
        ("Al.100.vol", [100, 100, 100], 70413, Some("Al.100")),
        ("cat10.vol", [40, 40, 40], 8043, Some("cat10")),
        ("bunny-32.vol", [35, 35, 35], 6808, Some("bunny-32")),
        ("bunny-64.vol", [64, 64, 64], 47705, Some("bunny-64")),
        ("bunny-128.vol", [128, 128, 128], 400264, Some("bunny-128")),
        (
            "lobsterCroped.vol",
            [51, 91, 31],
            138660,
            Some("lobsterCroped"),
        ),
        ("lobster.vol", [301, 324, 56], 3831352, None),
        (
            "synthetic_ball16_r7.vol",
            [16, 16, 16],
            0,
            Some("synthetic_ball16"),
        ),
    ];
    for &(name, dims, count, gold) in cases {
        let g = grid(&dgtal(name));
        assert_eq!(g.dims(), &dims, "{name}");
        if count > 0 {
            assert_eq!(g.count(), count, "{name}");
        }
        if let Some(gold) = gold {
            assert_eq!(g.count(), gold_object_count(gold), "{name} vs gold {gold}");
        }
    }
}

#[test]
fn synthetic_ball_is_the_announced_ball() {
    let img = read_image(&dgtal("synthetic_ball16_r7.vol"), &ReadOptions::default()).unwrap();
    assert_eq!(img.dims, vec![16, 16, 16]);
    assert_eq!(img.voxel_size, [1.0; 3]);
    let Values::U8(v) = &img.values else {
        panic!("{:?}", img.dims)
    };
    let mut expected = 0;
    for z in 0..16i64 {
        for y in 0..16i64 {
            for x in 0..16i64 {
                let inside = (x - 8).pow(2) + (y - 8).pow(2) + (z - 8).pow(2) < 49;
                expected += inside as usize;
                let i = index([16, 16, 16], [x as usize, y as usize, z as usize]);
                assert_eq!(v[i], if inside { 128 } else { 0 }, "({x},{y},{z})");
            }
        }
    }
    assert_eq!(img.threshold(0).unwrap().count(), expected);
}

#[test]
fn longvol_sample() {
    let img = read_image(&dgtal("test.longvol"), &ReadOptions::default()).unwrap();
    assert_eq!(img.dims, vec![16, 16, 16]);
    let Values::U64(v) = &img.values else {
        panic!("not u64: {:?}", img.values.len())
    };
    let at = index([16, 16, 16], [7, 7, 7]);
    assert_eq!(v[at], 45693);
    assert_eq!(v.iter().filter(|&&x| x != 0).count(), 1);
    // Thresholds above 8 bits work on 64-bit values.
    assert_eq!(img.threshold(45692).unwrap().count(), 1);
    assert_eq!(img.threshold(45693).unwrap().count(), 0);
}

#[test]
fn raw_sample() {
    let opts = ReadOptions {
        raw_dims: Some(vec![5, 5, 5]),
        raw_bytes: Some(4),
    };
    let img = read_image(&dgtal("raw32bits5x5x5.raw"), &opts).unwrap();
    assert_eq!(img.dims, vec![5, 5, 5]);
    assert!(matches!(img.values, Values::U32(_)));
    assert_eq!(img.values.max(), 16_000_000);
    assert_eq!(img.threshold(0).unwrap().count(), 64);
    // Wrong layouts are size errors, missing options say what is missing.
    let e = read_image(
        &dgtal("raw32bits5x5x5.raw"),
        &ReadOptions {
            raw_dims: Some(vec![5, 5, 5]),
            raw_bytes: Some(8),
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("expected 1000 bytes of voxel data, found 500"),
        "{e}"
    );
    let e = read_image(&dgtal("raw32bits5x5x5.raw"), &ReadOptions::default()).unwrap_err();
    assert!(
        matches!(e, Error::Invalid(_)) && e.to_string().contains("raw32bits5x5x5.raw"),
        "{e}"
    );
    let e = read_image(
        &dgtal("raw32bits5x5x5.raw"),
        &ReadOptions {
            raw_dims: Some(vec![125]),
            raw_bytes: Some(4),
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("2 or 3 axes"), "{e}");
}

#[test]
fn pgm3d_samples() {
    let cat = grid(&dgtal("cat10.pgm3d"));
    assert_eq!(cat.dims(), &[40, 40, 40]);
    // The same object as cat10.vol (the file says maxval 1 but stores 0/96, as DGtal allows).
    assert_eq!(cat, grid(&dgtal("cat10.vol")));
    let ball = read_image(&dgtal("ascii_ball.pgm3d"), &ReadOptions::default()).unwrap();
    assert_eq!(ball.dims, vec![9, 9, 9]);
    assert_eq!(ball.values.max(), 255);
    assert_eq!(ball.threshold(0).unwrap().count(), 257);
    assert!(ball.threshold(0).unwrap().get(index([9, 9, 9], [4, 4, 4])));
    // simple.pgm3d says P3D (binary) but holds 12 bytes of ASCII text for 2x2x2 voxels.
    let e = read_image(&dgtal("simple.pgm3d"), &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("simple.pgm3d") && e.contains("expected 8 bytes of voxel data, found 12"),
        "{e}"
    );
}

#[test]
fn volgallery_samples() {
    let cases: &[(&str, [usize; 3], usize)] = &[
        ("sphere-10.vol", [21, 21, 21], 4139),
        ("Torus_Knot-64.vol", [68, 68, 68], 75265),
        ("fertility-64.vol", [65, 65, 65], 17107),
        ("wdas_cloud_sixteenth.vol", [126, 86, 154], 415813),
        ("ellispoid-10-20-30.vol", [61, 61, 61], 24943),
        ("oneVoxel.vol", [3, 3, 3], 1),
    ];
    for &(name, dims, count) in cases {
        let g = grid(&gallery(name));
        assert_eq!(g.dims(), &dims, "{name}");
        assert_eq!(g.count(), count, "{name}");
    }
    assert!(grid(&gallery("oneVoxel.vol")).get(13));
    // Version 3 copies in both folders agree.
    assert_eq!(grid(&gallery("bunny-64.vol")), grid(&dgtal("bunny-64.vol")));
}

#[test]
fn write_vol_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    for spec in ["balls:20x17x9", "torus:24", "disk:13x7"] {
        let g = parse_shape(spec).unwrap();
        let path = dir.path().join("out.vol");
        write_vol(&path, &g, true).unwrap();
        let img = read_image(&path, &ReadOptions::default()).unwrap();
        let [x, y, z] = g.dims3();
        assert_eq!(img.dims, vec![x, y, z], "{spec}");
        let Values::U8(v) = &img.values else {
            panic!("{spec}")
        };
        assert!(v.iter().all(|&b| b == 0 || b == 255), "{spec}");
        let back = img.threshold(0).unwrap();
        assert_eq!(back.data(), g.data(), "{spec}");
        assert_eq!(back.count(), g.count(), "{spec}");
    }
    let bytes = std::fs::read(dir.path().join("out.vol")).unwrap();
    let header = "X: 13\nY: 7\nZ: 1\nVoxel-Size: 1\nAlpha-Color: 0\nVoxel-Endian: 0\nInt-Endian: 0123\nVersion: 2\n.\n";
    assert!(bytes.starts_with(header.as_bytes()));
    assert_eq!(bytes.len(), header.len() + 13 * 7);
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        names,
        vec![std::ffi::OsString::from("out.vol")],
        "no temporary file left"
    );
}

#[test]
fn version3_written_here_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let g = parse_shape("ellipsoid:30x20x10").unwrap();
    let path = dir.path().join("z.vol");
    let mut bytes = Vec::new();
    let voxels: Vec<u8> = g.data().iter().map(|&v| v * 200).collect();
    hdma::io::vol::encode_vol(g.dims3(), &voxels, 3, &mut bytes).unwrap();
    std::fs::write(&path, &bytes).unwrap();
    assert_eq!(grid(&path), g);
}

#[test]
fn pgm3d_ascii_and_binary_agree() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h, d) = (7usize, 5usize, 3usize);
    let value = |i: usize| ((i * 37) % 256) as u8;
    let n = w * h * d;
    let mut ascii = format!("P2-3D\n# generated\n{w} {h} {d}\n255\n");
    for i in 0..n {
        ascii.push_str(&format!(
            "{}{}",
            value(i),
            if i % w == w - 1 { "\n" } else { " " }
        ));
    }
    let mut binary = format!("P3D\n{w} {h} {d}\n# comment in the header\n255\n").into_bytes();
    binary.extend((0..n).map(value));
    let pa = dir.path().join("a.pgm3d");
    let pb = dir.path().join("b.PGM3D");
    std::fs::write(&pa, ascii).unwrap();
    std::fs::write(&pb, binary).unwrap();
    let a = read_image(&pa, &ReadOptions::default()).unwrap();
    let b = read_image(&pb, &ReadOptions::default()).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.dims, vec![w, h, d]);
    assert_eq!(a.values, Values::U8((0..n).map(value).collect()));
    for t in [0, 100, 254] {
        assert_eq!(a.threshold(t).unwrap(), b.threshold(t).unwrap());
    }
}

#[test]
fn pgm2d_ascii_binary_and_16_bit() {
    let dir = tempfile::tempdir().unwrap();
    let p2 = dir.path().join("a.pgm");
    let p5 = dir.path().join("b.pgm");
    let p5w = dir.path().join("c.pgm");
    std::fs::write(&p2, "P2\n3 2\n# c\n9\n0 1 2\n3 4 9\n").unwrap();
    std::fs::write(&p5, b"P5 3 2 9\n\x00\x01\x02\x03\x04\x09").unwrap();
    std::fs::write(
        &p5w,
        b"P5 3 2 1000\n\x00\x00\x00\x01\x03\xe8\x00\x03\x00\x04\x00\x09",
    )
    .unwrap();
    let a = read_image(&p2, &ReadOptions::default()).unwrap();
    let b = read_image(&p5, &ReadOptions::default()).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.dims, vec![3, 2]);
    let c = read_image(&p5w, &ReadOptions::default()).unwrap();
    assert_eq!(c.values, Values::U16(vec![0, 1, 1000, 3, 4, 9]));
    assert_eq!(
        read_grid(&p2, &ReadOptions::default(), 2).unwrap().count(),
        3
    );
}

/// Writes `bytes` to `dir/name`, reads it, and checks the error names the file and says `want`.
fn expect_error(dir: &Path, name: &str, bytes: &[u8], want: &str) {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    let opts = ReadOptions {
        raw_dims: Some(vec![4, 4, 4]),
        raw_bytes: Some(1),
    };
    let start = Instant::now();
    let e = match read_image(&path, &opts) {
        Ok(img) => panic!(
            "{name}: read {:?} instead of failing with '{want}'",
            img.dims
        ),
        Err(e) => e,
    };
    assert!(
        start.elapsed().as_secs_f64() < 2.0,
        "{name}: took {:?}",
        start.elapsed()
    );
    let msg = e.to_string();
    assert!(!msg.contains('\n'), "{name}: multi-line error {msg:?}");
    assert!(
        msg.contains(&*path.to_string_lossy()),
        "{name}: error does not name the file: {msg}"
    );
    assert!(msg.contains(want), "{name}: expected '{want}' in: {msg}");
}

fn vol_bytes(header: &str, data: &[u8]) -> Vec<u8> {
    let mut v = header.as_bytes().to_vec();
    v.extend_from_slice(data);
    v
}

fn zlib(data: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(data).unwrap();
    e.finish().unwrap()
}

const H222: &str = "X: 2\nY: 2\nZ: 2\nVoxel-Size: 1\nAlpha-Color: 0\nVoxel-Endian: 0\nInt-Endian: 0123\nVersion: 2\n.\n";

#[test]
fn malformed_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let v3 = |x: &str| format!("X: {x}\nY: 2\nZ: 2\nVersion: 3\n.\n");
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "trunc.vol",
            vol_bytes(H222, &[1; 5]),
            "expected 8 bytes of voxel data, found 5",
        ),
        (
            "long.vol",
            vol_bytes(H222, &[1; 9]),
            "expected 8 bytes of voxel data, found 9",
        ),
        (
            "lies.vol",
            vol_bytes("X: 100\nY: 100\nZ: 100\nVersion: 2\n.\n", &[1; 100]),
            "expected 1000000 bytes of voxel data, found 100",
        ),
        (
            "x0.vol",
            vol_bytes("X: 0\nY: 2\nZ: 2\nVersion: 2\n.\n", &[]),
            "at least one voxel",
        ),
        (
            "overflow.vol",
            vol_bytes("X: 4096\nY: 4096\nZ: 4096\nVersion: 2\n.\n", &[0]),
            "exceed the supported maximum",
        ),
        (
            "toolarge.vol",
            vol_bytes(
                "X: 99999999999999999999999\nY: 2\nZ: 2\nVersion: 2\n.\n",
                &[0],
            ),
            "X: value 99999999999999999999999 is too large",
        ),
        (
            "axis.vol",
            vol_bytes("X: 100000\nY: 1\nZ: 1\nVersion: 2\n.\n", &[0]),
            "exceeds the supported maximum",
        ),
        (
            // 4.1e9 voxels announced, 10 bytes present: must fail without allocating.
            "huge.vol",
            vol_bytes("X: 1600\nY: 1600\nZ: 1600\nVersion: 2\n.\n", &[0; 10]),
            "expected 4096000000 bytes of voxel data, found 10",
        ),
        (
            "hugez.vol",
            vol_bytes(
                "X: 1600\nY: 1600\nZ: 1600\nVersion: 3\n.\n",
                &zlib(&[0; 10]),
            ),
            "zlib stream of",
        ),
        (
            // Within the zlib ratio bound, but the stream is short.
            "shortz.vol",
            vol_bytes(&v3("3"), &zlib(&[7; 8])),
            "expected 12 bytes of voxel data, the zlib stream holds only 8",
        ),
        (
            "longz.vol",
            vol_bytes(&v3("1"), &zlib(&[7; 8])),
            "the zlib stream holds more",
        ),
        (
            "corruptz.vol",
            vol_bytes(&v3("2"), b"\x78\x9c\xff\xfe\xfd\xfc\xfb\xfa"),
            "corrupt zlib stream",
        ),
        (
            "notz.vol",
            vol_bytes(&v3("2"), &[0; 8]),
            "corrupt zlib stream",
        ),
        (
            "truncz.vol",
            vol_bytes(&v3("64"), &zlib(&(0..=255).collect::<Vec<u8>>())[..40]),
            "zlib",
        ),
        (
            "trailz.vol",
            vol_bytes(&v3("2"), &[zlib(&[1; 8]), b"junk".to_vec()].concat()),
            "4 bytes of trailing data after the zlib stream",
        ),
        (
            "nodot.vol",
            b"X: 2\nY: 2\nZ: 2\nVersion: 2\n".to_vec(),
            "no end line '.'",
        ),
        ("binary.vol", vec![0xAB; 4000], "not a .vol header"),
        ("empty.vol", Vec::new(), "the file is empty"),
        (
            "version.vol",
            vol_bytes("X: 2\nY: 2\nZ: 2\nVersion: 4\n.\n", &[0; 8]),
            "unsupported Version 4",
        ),
        (
            "noversion.vol",
            vol_bytes("X: 2\nY: 2\nZ: 2\n.\n", &[0; 8]),
            "missing header key Version",
        ),
        (
            "noz.vol",
            vol_bytes("X: 2\nY: 2\nVersion: 2\n.\n", &[0; 8]),
            "missing header key Z",
        ),
        (
            "nonnum.vol",
            vol_bytes("X: two\nY: 2\nZ: 2\nVersion: 2\n.\n", &[0; 8]),
            "header key X: 'two' is not a non-negative integer",
        ),
        (
            "negative.vol",
            vol_bytes("X: -2\nY: 2\nZ: 2\nVersion: 2\n.\n", &[0; 8]),
            "not a non-negative integer",
        ),
        (
            "voxsize.vol",
            vol_bytes(
                "X: 2\nY: 2\nZ: 2\nVoxel-Size: big\nVersion: 2\n.\n",
                &[0; 8],
            ),
            "header key Voxel-Size: 'big' is not a number",
        ),
        (
            "noline.vol",
            vol_bytes("X: 2\nY 2\nZ: 2\nVersion: 2\n.\n", &[0; 8]),
            "is not 'Key: value'",
        ),
        (
            "dup.vol",
            vol_bytes("X: 2\nX: 3\nY: 2\nZ: 2\nVersion: 2\n.\n", &[0; 8]),
            "duplicate header key X",
        ),
        (
            "endian.longvol",
            vol_bytes(
                "X: 1\nY: 1\nZ: 1\nLvoxel-Endian: 1\nVersion: 2\n.\n",
                &[0; 8],
            ),
            "Lvoxel-Endian: 1 is not supported",
        ),
        (
            "trunc.longvol",
            vol_bytes(
                "X: 2\nY: 2\nZ: 2\nLvoxel-Size: 4\nVersion: 2\n.\n",
                &[0; 32],
            ),
            "expected 64 bytes of voxel data, found 32",
        ),
        (
            "v3.longvol",
            vol_bytes("X: 2\nY: 2\nZ: 2\nVersion: 3\n.\n", &zlib(&[0; 64])),
            "unsupported Version 3",
        ),
        (
            "over.pgm3d",
            b"P2-3D\n2 1 1\n9\n3 10\n".to_vec(),
            "value 10 exceeds maxval 9 (voxel 1)",
        ),
        (
            "over.pgm",
            b"P5\n2 1\n9\n\x03\x0a".to_vec(),
            "value 10 exceeds maxval 9 (voxel 1)",
        ),
        (
            "few.pgm3d",
            b"P2-3D\n2 2 2\n255\n1   2   3   \n".to_vec(),
            "expected 8 values, found 3",
        ),
        (
            "many.pgm",
            b"P2\n2 1\n255\n1 2 3\n".to_vec(),
            "more than the expected 2 values",
        ),
        (
            "word.pgm3d",
            b"P2-3D\n2 1 1\n255\n1 two\n".to_vec(),
            "value two is not a non-negative integer",
        ),
        (
            "trunc.pgm3d",
            b"P3D\n4 4 4\n255\n\x00\x01".to_vec(),
            "expected 64 bytes of voxel data, found 2",
        ),
        (
            "trunc16.pgm",
            b"P5\n2 2\n65535\n\x00\x01\x02".to_vec(),
            "expected 8 bytes of voxel data, found 3",
        ),
        (
            "magic.pgm3d",
            b"P5\n2 2\n255\n\x00\x01\x02\x03".to_vec(),
            "unknown magic 'P5'",
        ),
        ("magic.pgm", b"GIF89a".to_vec(), "unknown magic 'GIF89a'"),
        (
            "maxval.pgm",
            b"P2\n1 1\n70000\n1\n".to_vec(),
            "maxval 70000 is out of range",
        ),
        (
            "hdr.pgm3d",
            b"P2-3D\n2 2 2\n".to_vec(),
            "header ends before the maxval",
        ),
        (
            "dimword.pgm3d",
            b"P2-3D\n2 x 2\n255\n".to_vec(),
            "height 'x' is not a non-negative integer",
        ),
        (
            "zero.pgm3d",
            b"P3D\n2 0 2\n255\n".to_vec(),
            "at least one voxel",
        ),
        (
            "hugeascii.pgm3d",
            b"P2-3D\n1600 1600 1600\n255\n0 0 0\n".to_vec(),
            "expected 4096000000 values, but only",
        ),
        (
            "hugebin.pgm3d",
            b"P3D\n1600 1600 1600\n255\n\0\0".to_vec(),
            "expected 4096000000 bytes",
        ),
        (
            "small.raw",
            vec![0; 63],
            "expected 64 bytes of voxel data, found 63",
        ),
        (
            "big.raw",
            vec![0; 65],
            "expected 64 bytes of voxel data, found 65",
        ),
        (
            "shape.obj",
            b"v 0 0 0\n".to_vec(),
            "unknown extension '.obj': supported formats are .vol, .longvol, .pgm3d, .pgm, .raw",
        ),
        ("noext", b"X: 1\n".to_vec(), "no file extension"),
    ];
    for (name, bytes, want) in &cases {
        expect_error(d, name, bytes, want);
    }
}

#[test]
fn every_prefix_of_real_files_fails_cleanly() {
    // Truncating a real file anywhere gives an error, never a panic or a wrong image.
    let tmp = tempfile::tempdir().unwrap();
    for name in [
        "cat10.vol",
        "test.longvol",
        "ascii_ball.pgm3d",
        "synthetic_ball16_r7.vol",
    ] {
        let bytes = std::fs::read(dgtal(name)).unwrap();
        let path = tmp.path().join(name);
        let step = (bytes.len() / 97).max(1);
        // Stop before the last value so that no cut leaves a complete file.
        for n in (0..bytes.len() - 4).step_by(step) {
            std::fs::write(&path, &bytes[..n]).unwrap();
            let r = read_image(&path, &ReadOptions::default());
            let e = r
                .err()
                .unwrap_or_else(|| panic!("{name} cut at {n} read fine"));
            assert!(e.to_string().contains(name), "{e}");
        }
    }
}

#[test]
fn missing_file() {
    let e = read_image(
        Path::new("/nonexistent/dir/ghost.vol"),
        &ReadOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(e, Error::Io { .. }), "{e:?}");
    assert!(
        e.to_string().starts_with("/nonexistent/dir/ghost.vol: "),
        "{e}"
    );
    assert!(!e.to_string().contains('\n'));
}

#[test]
fn write_atomic_refuses_to_overwrite() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("out.vol");
    std::fs::write(&path, "old").unwrap();
    let e = write_atomic(&path, false, |w| {
        w.write_all(b"new").map_err(|e| Error::io("x", e))
    })
    .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("out.vol") && msg.contains("exists (use --force to overwrite)"),
        "{msg}"
    );
    assert!(
        matches!(&e, Error::Io { source, .. } if source.kind() == std::io::ErrorKind::AlreadyExists)
    );
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
    let g = parse_shape("ball:8").unwrap();
    assert!(write_vol(&path, &g, false).is_err());
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
    // With the flag the file is replaced.
    write_atomic(&path, true, |w| {
        w.write_all(b"new").map_err(|e| Error::io("x", e))
    })
    .unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
    // A fresh path without the flag is fine.
    let fresh = tmp.path().join("fresh.vol");
    write_vol(&fresh, &g, false).unwrap();
    assert_eq!(grid(&fresh), g);
    assert_eq!(
        std::fs::read_dir(tmp.path()).unwrap().count(),
        2,
        "no temporary file left"
    );
}

#[test]
fn write_atomic_leaves_nothing_when_the_writer_fails() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("out.vol");
    let e = write_atomic(&path, false, |w| {
        w.write_all(&[7; 100_000]).map_err(|e| Error::io("x", e))?;
        Err(Error::Invalid("writer gave up".into()))
    })
    .unwrap_err();
    assert!(e.to_string().contains("writer gave up"));
    assert_eq!(
        std::fs::read_dir(tmp.path()).unwrap().count(),
        0,
        "partial or temporary file left"
    );
    // A failing writer does not touch an existing file either.
    std::fs::write(&path, "old").unwrap();
    assert!(write_atomic(&path, true, |_| Err(Error::Invalid("no".into()))).is_err());
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1);
    // Unwritable directory: an I/O error naming the temporary path, nothing created.
    let e = write_atomic(&tmp.path().join("no/such/dir/x.vol"), false, |_| Ok(())).unwrap_err();
    assert!(
        matches!(e, Error::Io { .. }) && e.to_string().contains("x.vol"),
        "{e}"
    );
}

#[test]
fn same_file_detects_aliases() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a.vol");
    std::fs::write(&a, "x").unwrap();
    std::fs::create_dir(tmp.path().join("sub")).unwrap();
    let alias = tmp.path().join("sub/../a.vol");
    assert!(same_file(&a, &alias));
    assert!(same_file(&a, &a));
    assert!(!same_file(&a, &tmp.path().join("b.vol")));
    #[cfg(unix)]
    {
        let link = tmp.path().join("link.vol");
        std::os::unix::fs::symlink(&a, &link).unwrap();
        assert!(same_file(&a, &link));
        let hard = tmp.path().join("hard.vol");
        std::fs::hard_link(&a, &hard).unwrap();
        assert!(same_file(&a, &hard));
    }
    std::fs::write(tmp.path().join("c.vol"), "x").unwrap();
    assert!(!same_file(&a, &tmp.path().join("c.vol")));
}

#[test]
#[ignore = "reads a 1024³ volume (1 GiB decoded); run with --ignored"]
fn large_gallery_file() {
    let start = Instant::now();
    let img = read_image(&gallery("buddha-1024.vol"), &ReadOptions::default()).unwrap();
    assert_eq!(img.dims, vec![1024, 1024, 1024]);
    let g = img.threshold(0).unwrap();
    assert!(g.count() > 0 && g.count() < g.len());
    eprintln!("buddha-1024: {} voxels in {:?}", g.count(), start.elapsed());
}
