//! Rust structs shared with the WGSL kernels, each declared once: `wgsl_struct!` defines the
//! `#[repr(C)]` Rust struct and generates its WGSL twin (`WGSL`) and its member offsets
//! (`FIELDS`, from `std::mem::offset_of!`), which `tests/stages/shaders.rs` checks against naga's
//! layout of every kernel. Also the generated prelude every kernel starts with ([`prelude`]):
//! the workgroup size, the thread index, the uniform parameters and the RDMA-marks header.

/// A `#[repr(C)]` struct with its WGSL declaration (`WGSL`) and member offsets (`FIELDS`).
/// Each field gives its WGSL type after `=>`.
macro_rules! wgsl_struct {
    (
        $(#[doc = $doc:literal])*
        pub struct $name:ident as $wname:literal {
            $( $(#[doc = $fdoc:literal])* $field:ident : $ty:ty => $wty:literal ),* $(,)?
        }
    ) => {
        $(#[doc = $doc])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct $name {
            $( $(#[doc = $fdoc])* pub $field: $ty, )*
        }

        impl $name {
            /// The WGSL declaration of this struct.
            pub const WGSL: &'static str = concat!(
                "struct ", $wname, " {\n",
                $( "    ", stringify!($field), ": ", $wty, ",\n", )*
                "}\n"
            );
            /// `(member, byte offset)` in declaration order.
            pub const FIELDS: &'static [(&'static str, usize)] =
                &[$( (stringify!($field), std::mem::offset_of!($name, $field)) ),*];
        }
    };
}
pub(crate) use wgsl_struct;

/// Workgroup size of every kernel (`WG` in the generated prelude, `@workgroup_size(WG)`).
pub const WORKGROUP: u32 = 64;

wgsl_struct! {
    /// Uniform parameters of one dispatch (binding 0 of every volume kernel, `P` in WGSL).
    /// Each field has one meaning; the kernels that read it are named.
    pub struct Params as "Params" {
        /// Input extents (x, y, z, 0).
        din: [u32; 4] => "vec4<u32>",
        /// Output extents (x, y, z, 0).
        dout: [u32; 4] => "vec4<u32>",
        /// Pass axis (line kernels, object_bits).
        axis: u32 => "u32",
        /// Border mode of the EDT: 0 = background, 1 = ignore.
        border: u32 => "u32",
        /// First power pass: the sites come from DT² (power_pass).
        first: u32 => "u32",
        /// OR reduction factor (or_reduce).
        factor: u32 => "u32",
        /// Resampling scale: query k at `qs·k` (reverse_pass, hamming_pass).
        qs: i32 => "i32",
        /// Resampling scale: site j at `ps·j + po`.
        ps: i32 => "i32",
        /// Resampling scale offset.
        po: i32 => "i32",
        /// Threads doing work; the others return at once (set by the dispatcher).
        threads: u32 => "u32",
        /// Last power pass: also mark the RDMA (power_pass).
        mark: u32 => "u32",
        /// Capacity, in (index, dt) pairs, of the list rdma_compact fills.
        list_cap: u32 => "u32",
        /// The value `fill` writes to every voxel (ball_scatter.fill).
        fill: i32 => "i32",
        /// Lines of the packed object (object_bits).
        lines: u32 => "u32",
    }
}

const _: () = assert!(std::mem::size_of::<Params>() % 16 == 0);

wgsl_struct! {
    /// The header of the RDMA-marks buffer that the last power pass fills: it is followed by
    /// `bit_words` words of bits (bit `i` = voxel `i` is a marked site) and then a list of
    /// `list_cap` `(index, dt)` pairs, appended by the thread that set a bit. In WGSL the
    /// buffer is `RdmaMarks` (atomic counter and words, power_pass) or `RdmaMarksRead`
    /// (rdma_compact), both generated from this struct by [`rdma_wgsl`].
    pub struct RdmaHeader as "RdmaHeader" {
        /// Sites marked so far (may exceed `list_cap`: then the list overflowed).
        marked: u32 => "u32",
        /// Words of the bit set.
        bit_words: u32 => "u32",
        /// Capacity of the list, in pairs.
        list_cap: u32 => "u32",
        /// Padding to 16 bytes.
        pad: u32 => "u32",
    }
}

/// Words of [`RdmaHeader`].
pub const RDMA_HEADER_WORDS: usize = std::mem::size_of::<RdmaHeader>() / 4;
const _: () = assert!(RDMA_HEADER_WORDS == 4 && RdmaHeader::FIELDS.len() == 4);

/// The two WGSL views of the RDMA-marks buffer: `RdmaMarks` (read-write: `marked` and the
/// words atomic) and `RdmaMarksRead` (read-only), each the [`RdmaHeader`] members (all `u32`)
/// followed by `words`, the bits and the list.
pub fn rdma_wgsl() -> String {
    let mut s = String::new();
    for (name, atomic) in [("RdmaMarks", true), ("RdmaMarksRead", false)] {
        s.push_str(&format!("struct {name} {{\n"));
        for (f, _) in RdmaHeader::FIELDS {
            let t = if atomic && *f == "marked" {
                "atomic<u32>"
            } else {
                "u32"
            };
            s.push_str(&format!("    {f}: {t},\n"));
        }
        let w = if atomic { "atomic<u32>" } else { "u32" };
        s.push_str(&format!("    words: array<{w}>,\n}}\n"));
    }
    s
}

/// The start of every kernel's module: the workgroup size and the linear thread index over a
/// 2-D grid of workgroups (x up to 65535).
pub fn thread_prelude() -> String {
    format!(
        "// ---- generated: workgroup size and thread index ----\n\
         const WG: u32 = {WORKGROUP}u;\n\
         fn thread_id(wg: vec3<u32>, nwg: vec3<u32>, li: u32) -> u32 {{\n    \
         return (wg.y * nwg.x + wg.x) * WG + li;\n}}\n"
    )
}

/// The generated prelude of the volume kernels: [`thread_prelude`], [`Params`] bound at
/// binding 0 as `P`, and the RDMA-marks views.
pub fn prelude() -> String {
    format!(
        "{}// ---- generated: uniform parameters ----\n{}\
         @group(0) @binding(0) var<uniform> P: Params;\n\
         // ---- generated: RDMA marks ----\n{}",
        thread_prelude(),
        Params::WGSL,
        rdma_wgsl()
    )
}
