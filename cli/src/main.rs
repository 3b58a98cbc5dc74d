//! `metriscope`: the user-facing command line.

mod bag_cmd;
mod bench_dds;
mod dyn_topics;
mod eval_cmd;
mod eval_graph;
mod export_cmd;
mod frame_names;
mod labels_cmd;
mod launch_cmd;
mod plot;
mod scared_cmd;
mod sim_cmd;
mod train_cmd;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "metriscope",
    version,
    about = "Metric 3D perception for monocular endoscopy: bag tools, benchmarks"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// rosbag2 MCAP bags: info, play, record.
    #[command(subcommand)]
    Bag(BagCommand),
    /// Render a simulated endoscopy sequence with ground truth into a bag.
    Sim(sim_cmd::SimArgs),
    /// The SCARED dataset: convert a keyframe directory into a bag.
    #[command(subcommand)]
    Scared(scared_cmd::ScaredCommand),
    /// Train the networks (self-supervised, from bags).
    #[command(subcommand)]
    Train(train_cmd::TrainCommand),
    /// Labels for the metric student, built from bags without ground truth.
    #[command(subcommand)]
    Labels(labels_cmd::LabelsCommand),
    /// Evaluate depth, poses or a reconstruction against ground truth.
    #[command(subcommand)]
    Eval(eval_cmd::EvalCommand),
    /// Benchmarks that print a table.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Export a bag's outputs to other formats.
    #[command(subcommand)]
    Export(export_cmd::ExportCommand),
    /// Run a node graph from a ROS 2 YAML launch file (each node its own process).
    Launch(launch_cmd::LaunchArgs),
}

#[derive(Debug, Subcommand)]
enum BagCommand {
    /// Topics, types, message counts and duration (like `ros2 bag info`).
    Info { bag: PathBuf },
    /// Publish a bag over DDS with its recorded timing.
    Play(bag_cmd::PlayArgs),
    /// Record topics from DDS into a bag.
    Record(bag_cmd::RecordArgs),
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// DDS throughput between two processes on loopback (images at 320x256 and 1280x1024).
    Dds(bench_dds::BenchArgs),
    /// The receiving side of `bench dds` (started by it).
    #[command(hide = true)]
    DdsPeer(bench_dds::PeerArgs),
}

fn main() -> ExitCode {
    metriscope_node_kit::init_logging(None);
    let cli = Cli::parse();
    // The launcher handles its own signals: it stops its processes in order, and a second
    // Ctrl-C kills them rather than leaving them behind.
    if let Command::Launch(a) = &cli.command {
        return match launch_cmd::run(a) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        };
    }
    let shutdown = match metriscope_node_kit::Shutdown::install() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: installing signal handlers: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = match &cli.command {
        Command::Bag(BagCommand::Info { bag }) => bag_cmd::info(bag),
        Command::Bag(BagCommand::Play(a)) => bag_cmd::play(a, &shutdown),
        Command::Bag(BagCommand::Record(a)) => bag_cmd::record(a, &shutdown),
        Command::Sim(a) => sim_cmd::run(a),
        Command::Eval(c) => eval_cmd::run(c),
        Command::Scared(c) => scared_cmd::run(c),
        Command::Train(c) => train_cmd::run(c),
        Command::Labels(c) => labels_cmd::run(c),
        Command::Export(c) => export_cmd::run(c),
        Command::Bench(BenchCommand::Dds(a)) => bench_dds::run(a),
        Command::Bench(BenchCommand::DdsPeer(a)) => bench_dds::peer(a, &shutdown),
        Command::Launch(_) => unreachable!("handled above"),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
