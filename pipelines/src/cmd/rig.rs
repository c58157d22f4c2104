//! `ferncap rig info FILE`.

use clap::Subcommand;
use ferncap_core::rig::Rig;

use super::CliResult;

#[derive(Subcommand)]
pub enum RigCommand {
    /// Print a rig's blendshape names, vertex and triangle counts, bounds (mm) and sample region.
    Info {
        /// A .glb/.gltf file, or `default` for the built-in actor.
        file: String,
        /// Print as JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(cmd: RigCommand) -> CliResult {
    match cmd {
        RigCommand::Info { file, json } => {
            let rig = Rig::load(&file)?;
            let (lo, hi) = rig.bounds();
            let (flo, fhi) = rig.sample_region_bounds();
            if json {
                let v = serde_json::json!({
                    "name": rig.name(),
                    "vertices": rig.vertex_count(),
                    "triangles": rig.triangle_count(),
                    "primitives": rig.primitives().iter().map(|p| serde_json::json!({
                        "name": p.name, "triangles": p.triangle_count,
                        "material": rig.materials()[p.material as usize].name,
                    })).collect::<Vec<_>>(),
                    "blendshapes": rig.blendshape_names(),
                    "bounds_mm": [lo.to_array(), hi.to_array()],
                    "sample_region": {
                        "vertices": rig.sample_region().len(),
                        "triangles": rig.sample_triangles().len(),
                        "area_mm2": rig.sample_region_area(),
                        "bounds_mm": [flo.to_array(), fhi.to_array()],
                        "source": rig.sample_region_source().describe(),
                    },
                    "landmarks": rig.landmarks().map(|l| l.len()),
                });
                outln!("{}", serde_json::to_string_pretty(&v)?);
                return Ok(());
            }
            outln!("rig           {}", rig.name());
            outln!("vertices      {}", rig.vertex_count());
            outln!("triangles     {}", rig.triangle_count());
            for p in rig.primitives() {
                let m = &rig.materials()[p.material as usize];
                let tex = m
                    .texture
                    .as_ref()
                    .map(|t| format!(", texture {}×{}", t.width(), t.height()))
                    .unwrap_or_default();
                outln!(
                    "  primitive   {:<16} {:>7} triangles  material {}{}",
                    p.name,
                    p.triangle_count,
                    m.name,
                    tex
                );
            }
            outln!(
                "bounds (mm)   x {:.1} … {:.1}   y {:.1} … {:.1}   z {:.1} … {:.1}",
                lo.x,
                hi.x,
                lo.y,
                hi.y,
                lo.z,
                hi.z
            );
            outln!(
                "sample region {} vertices, {} triangles, {:.0} mm² ({})",
                rig.sample_region().len(),
                rig.sample_triangles().len(),
                rig.sample_region_area(),
                rig.sample_region_source().describe()
            );
            outln!(
                "  bounds (mm) x {:.1} … {:.1}   y {:.1} … {:.1}   z {:.1} … {:.1}",
                flo.x,
                fhi.x,
                flo.y,
                fhi.y,
                flo.z,
                fhi.z
            );
            match rig.landmarks() {
                Some(l) => outln!("landmarks     {}", l.len()),
                None => outln!("landmarks     none"),
            }
            outln!("blendshapes   {}", rig.blendshape_count());
            for chunk in rig.blendshape_names().chunks(6) {
                outln!("  {}", chunk.join(", "));
            }
            Ok(())
        }
    }
}
