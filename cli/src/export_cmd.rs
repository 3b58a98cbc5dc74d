//! `metriscope export ply BAG --out X.ply`: the last `/surfel_cloud` of a bag as a PLY
//! point cloud with normals, colours, radius and confidence (what the `surfel_fusion`
//! node's `ply_path` writes at shutdown).

use std::path::PathBuf;

use anyhow::{Context as _, bail};
use clap::{Args, Subcommand};
use metriscope_bag::BagReader;
use metriscope_msgs::sensor_msgs::PointCloud2;
use metriscope_msgs::surfel_cloud::from_cloud;
use nalgebra::{Point3, Vector3};
use surfel_fusion::Surfel;

#[derive(Debug, Subcommand)]
pub enum ExportCommand {
    /// The last surfel cloud of a bag as PLY (x y z, nx ny nz, red green blue, radius,
    /// confidence).
    Ply(PlyArgs),
}

#[derive(Debug, Args)]
pub struct PlyArgs {
    pub bag: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value = "/surfel_cloud")]
    pub topic: String,
}

pub fn run(cmd: &ExportCommand) -> anyhow::Result<()> {
    match cmd {
        ExportCommand::Ply(a) => ply(a),
    }
}

fn ply(a: &PlyArgs) -> anyhow::Result<()> {
    let mut last: Option<PointCloud2> = None;
    for m in BagReader::open(&a.bag)? {
        let m = m?;
        if m.topic.name == a.topic {
            let cloud = m
                .decode::<PointCloud2>()
                .with_context(|| format!("{}: {}", a.bag.display(), a.topic))?;
            last = Some(cloud);
        }
    }
    let Some(cloud) = last else {
        bail!("{}: no message on {}", a.bag.display(), a.topic);
    };
    let points = from_cloud(&cloud).with_context(|| format!("{}: {}", a.bag.display(), a.topic))?;
    let surfels: Vec<Surfel> = points
        .iter()
        .map(|p| Surfel {
            position: Point3::from(p.position),
            normal: Vector3::from(p.normal),
            color: [p.rgba[0], p.rgba[1], p.rgba[2]],
            radius: p.radius,
            confidence: p.confidence,
            init_time: 0,
            last_update: 0,
        })
        .collect();
    let file =
        std::fs::File::create(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut w = std::io::BufWriter::new(file);
    surfel_fusion::ply::write_surfels(
        &mut w,
        &surfels,
        &format!(
            "metriscope surfel cloud from {} ({}), frame {}, metres",
            a.bag.display(),
            a.topic,
            cloud.header.frame_id
        ),
    )
    .with_context(|| format!("writing {}", a.out.display()))?;
    std::io::Write::flush(&mut w)?;
    println!("{}: {} surfels", a.out.display(), surfels.len());
    Ok(())
}
