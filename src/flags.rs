//! The library's messages name options as the library spells them (`BuildOptions::branch`,
//! `Border::Background`); the command line shows its own flags instead. This is the one map
//! from one to the other (the CLI's error line and the batch reports use it).

/// Library spellings and the command-line flags they stand for.
const FLAGS: &[(&str, &str)] = &[
    ("Algorithm::Reversible", "--algorithm reversible"),
    ("BuildOptions::max_spheres", "--max-spheres"),
    ("BuildOptions::branch", "--branch"),
    ("BuildOptions::nested", "--nested"),
    ("BuildOptions::dag", "--dag"),
    ("Border::Background", "--border background"),
    ("VoxelizeOptions::voxel_size", "--voxel-size"),
    ("VoxelizeOptions::resolution", "--resolution"),
    ("VoxelizeOptions::conservative", "--conservative"),
];

/// `msg` with every library option name replaced by its command-line flag.
pub fn as_flags(msg: &str) -> String {
    FLAGS
        .iter()
        .fold(msg.to_string(), |s, (lib, flag)| s.replace(lib, flag))
}

#[cfg(test)]
mod tests {
    #[test]
    fn library_names_become_flags() {
        assert_eq!(
            super::as_flags("use Algorithm::Reversible with BuildOptions::dag"),
            "use --algorithm reversible with --dag"
        );
        assert_eq!(
            super::as_flags("BuildOptions::branch 1: x"),
            "--branch 1: x"
        );
        assert_eq!(super::as_flags("plain"), "plain");
    }
}
