use std::time::Instant;
fn main() {
    let p = std::env::args().nth(1).unwrap();
    let m = hdma::mesh::read_mesh(std::path::Path::new(&p)).unwrap();
    let o = hdma::mesh::VoxelizeOptions::default();
    let t = Instant::now();
    let v = hdma::mesh::voxelize(
        &m,
        &hdma::mesh::VoxelizeOptions {
            conservative: true,
            ..o
        },
        &mut |_| {},
    )
    .unwrap();
    eprintln!("voxelize conservative {:?}", t.elapsed());
    let t = Instant::now();
    let s = hdma::mesh::bound::surface(
        &hdma::mesh::bound::to_voxel_space(&m, &v.world),
        v.grid.dims3(),
    );
    eprintln!(
        "surface {:?} ({} voxels, {} pts)",
        t.elapsed(),
        s.voxels.len(),
        s.voxels.iter().map(|x| x.1.len()).sum::<usize>()
    );
    let t = Instant::now();
    let (v, s) = hdma::mesh::bound::voxelize_bounded(&m, &o, &mut |_| {}).unwrap();
    eprintln!("voxelize_bounded {:?}", t.elapsed());
    let t = Instant::now();
    let (mut tree, _) = hdma::tree::build(
        &mut hdma::backend::CpuBackend,
        &v.grid,
        &Default::default(),
        &mut |_| {},
    )
    .unwrap();
    eprintln!("build {:?}", t.elapsed());
    let t = Instant::now();
    hdma::mesh::bound::bound_tree(&mut tree, &s).unwrap();
    eprintln!("bound {:?}", t.elapsed());
}
