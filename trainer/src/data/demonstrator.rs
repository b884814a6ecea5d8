//! The demonstrator's data generated in this process (`sim-server generate`'s library
//! call): the pipeline's `--in-process` path and the sweeps' cached datasets.

use std::path::Path;

/// Writes the PID demonstrator's dataset for `patient` under simulation `config` into
/// `dir`, in this process, replacing one already there.
pub fn generate_demonstrator_data(
    catalog: &sim_server::Catalog,
    patient: &str,
    samples: u64,
    seed: u64,
    config: sim_server::SimConfig,
    dir: &Path,
) -> sim_server::Result<()> {
    let request = sim_server::generate::GenerateRequest {
        patients: catalog.select(patient)?,
        copies: 1,
        samples,
        seed,
        out_dir: dir.to_path_buf(),
        overwrite: true,
        config,
    };
    sim_server::generate::generate(catalog, &request, &|_| {})?;
    Ok(())
}
