//! Surveys a built-in building into a folder: `cargo run --release -p storey-sim --example survey -- A /tmp/out`.
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let spec = storey_sim::BuildingSpec::resolve(args.get(1).map_or("A", |s| s.as_str()))?;
    let dir = std::path::PathBuf::from(args.get(2).map_or("/tmp/storey-survey", |s| s.as_str()));
    let t = std::time::Instant::now();
    let r = storey_sim::survey(spec, &dir, &storey_sim::SurveyOptions::default(), &mut |m| eprintln!("{m}"))?;
    eprintln!("{} floors in {:.1} s", r.floors.len(), t.elapsed().as_secs_f64());
    Ok(())
}
