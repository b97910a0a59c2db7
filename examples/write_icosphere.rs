//! Write an icosphere (or an ellipsoid) as a Wavefront OBJ file, for mesh scenes (docs/meshes.md).
//!
//! `cargo run --example write_icosphere -- OUT.obj RADIUS SUBDIVISIONS [B C]`: with `B C`, the
//! ellipsoid of semi-axes `RADIUS B C`.

use glam::DVec3;
use sssfit::mesh::Mesh;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 3 && args.len() != 5 {
        return Err("usage: write_icosphere OUT.obj RADIUS SUBDIVISIONS [B C]".into());
    }
    let a: f64 = args[1].parse()?;
    let n: u32 = args[2].parse()?;
    let mesh = if args.len() == 5 {
        Mesh::ellipsoid(DVec3::new(a, args[3].parse()?, args[4].parse()?), n)?
    } else {
        Mesh::icosphere(a, n)?
    };
    mesh.write_obj(std::path::Path::new(&args[0]))?;
    println!("{}: {} triangles", args[0], mesh.triangles().len());
    Ok(())
}
