//! `cargo run --release -p nerfprior-report --example write_report -- RUN`: rebuilds RUN/report.html.
fn main() -> anyhow::Result<()> {
    let run = std::env::args().nth(1).ok_or_else(|| anyhow::anyhow!("usage: write_report RUN"))?;
    let p = report::write(std::path::Path::new(&run), &report::Options { up: None, ..Default::default() })?;
    println!("{}", p.display());
    Ok(())
}
