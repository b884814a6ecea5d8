//! Criterion benches of the hot paths, each seeded and with its set-up outside the timing:
//! one simulated minute of a patient (the exact DOPRI5 integrator), one cohort tick of all
//! 30 patients under their PID demonstrators, one TD3+BC update of the paper's networks,
//! one dataset row written, and one observation → dose round trip over iceoryx2 shared
//! memory (both ends in this process, so the figure is the IPC path's own cost, without a
//! thread wake-up). `cargo bench -p benches`; `-- --quick` for a short run.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use ipc_types::channel::{Channels, Role};
use ipc_types::{BatchHeader, BatchKind, DoseRecord, ObservationRecord, MESSAGE_VERSION};
use sim_server::controller::BasalController;
use sim_server::patient::{Integrator, PatientModel};
use sim_server::{Catalog, SimConfig};

fn patient_minute(c: &mut Criterion) {
    let catalog = Catalog::embedded();
    let params = catalog.patient("adult#003").expect("adult#003");
    let basal = params.basal_u_per_min();
    let mut patient = PatientModel::new(Arc::clone(&params), Integrator::Exact);
    c.bench_function("patient_minute/adult#003", |b| {
        b.iter(|| {
            // a day at the basal rate, then back to the initial state: the same minutes every time
            if patient.minute() >= 1440 {
                patient.reset();
            }
            black_box(patient.step_minute(0.0, basal).expect("minute"))
        })
    });
}

fn cohort_tick(c: &mut Criterion) {
    let catalog = Catalog::embedded();
    let patients = catalog.select("all").expect("all");
    let (mut cohort, mut controllers) =
        sim_server::bench::demonstrator_cohort(&catalog, SimConfig::default(), &patients, 0).expect("cohort");
    let mut doses = vec![0.0; patients.len()];
    c.bench_function("cohort_tick/30_patients", |b| {
        b.iter(|| {
            for ((dose, o), ctl) in doses.iter_mut().zip(cohort.observations()).zip(&mut controllers) {
                *dose = ctl.act(&o);
            }
            black_box(cohort.step(&doses).expect("tick"))
        })
    });
}

fn td3_update(c: &mut Criterion) {
    use trainer::learn::bench::{bench_setup, Engine};
    for (engine, name) in [(Engine::Fast, "fast"), (Engine::Burn, "burn")] {
        let (mut agent, batches) = bench_setup(engine);
        let mut k = 0;
        c.bench_function(&format!("td3bc_update/{name}/paper_networks_batch_256"), |b| {
            b.iter(|| {
                k = (k + 1) % batches.len();
                black_box(agent.update(&batches[k], trainer::learn::PRIOR_ALPHA))
            })
        });
    }
}

fn dataset_row(c: &mut Criterion) {
    let catalog = Catalog::embedded();
    let patients = catalog.select("adult#003").expect("adult#003");
    let (mut cohort, mut controllers) =
        sim_server::bench::demonstrator_cohort(&catalog, SimConfig::default(), &patients, 0).expect("cohort");
    let dose = controllers[0].act(&cohort.observations()[0]);
    let transition = cohort.step(&[dose]).expect("tick")[0];
    let dir = tempfile::tempdir().expect("tmp");
    let mut writer =
        sim_server::dataset::CsvTransitionWriter::create_streaming(&dir.path().join("adult_003.csv"), "adult#003")
            .expect("writer");
    c.bench_function("dataset_row/write", |b| {
        b.iter(|| writer.write_row(black_box(sim_server::dataset::Row::from(&transition))).expect("row"))
    });
}

fn ipc_round_trip(c: &mut Criterion) {
    const N: usize = 30;
    let run = format!("bench-{}", std::process::id());
    let sim = Channels::open(&run, "bench-sim", Role::Simulator).expect("simulator channels");
    let ctl = Channels::open(&run, "bench-ctl", Role::Controller).expect("controller channels");
    let obs_pub = sim.observation_publisher(N).expect("observation publisher");
    let dose_sub = sim.dose_subscriber().expect("dose subscriber");
    let obs_sub = ctl.observation_subscriber().expect("observation subscriber");
    let dose_pub = ctl.dose_publisher(N).expect("dose publisher");
    let header = |tick: u64| BatchHeader {
        version: MESSAGE_VERSION,
        kind: BatchKind::Data as u32,
        tick,
        cohort_size: N as u32,
        reserved: 0,
    };
    let mut tick = 0u64;
    c.bench_function("ipc_round_trip/30_slots", |b| {
        b.iter(|| {
            tick += 1;
            let mut obs = obs_pub.loan_slice_uninit(N).expect("loan");
            *obs.user_header_mut() = header(tick);
            let obs = obs.write_from_fn(|i| ObservationRecord { slot: i as u32, ..Default::default() });
            obs.send().expect("send observations");
            let got = obs_sub.receive().expect("receive").expect("an observation batch");
            let mut doses = dose_pub.loan_slice_uninit(N).expect("loan");
            *doses.user_header_mut() = *got.user_header();
            let doses =
                doses.write_from_fn(|i| DoseRecord { slot: got.payload()[i].slot, reserved: 0, basal_u_per_min: 0.01 });
            doses.send().expect("send doses");
            black_box(dose_sub.receive().expect("receive").expect("a dose batch").user_header().tick)
        })
    });
}

criterion_group!(benches, patient_minute, cohort_tick, td3_update, dataset_row, ipc_round_trip);
criterion_main!(benches);
