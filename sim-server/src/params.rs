//! Parameter tables of simglucose 0.2.11 (MIT): the 30 virtual patients, their therapy
//! settings (Quest), the CGM sensors and the pumps. Files come in (embedded copies by
//! default, or a folder given by the user); typed, validated parameter sets go out.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Result, SimError};
pub use crate::patient_params::{ModelParams, PatientParams, N_STATES};

const VPATIENT_FILE: &str = "vpatient_params.csv";
const QUEST_FILE: &str = "Quest.csv";
const SENSOR_FILE: &str = "sensor_params.csv";
const PUMP_FILE: &str = "pump_params.csv";

const EMBEDDED_VPATIENT: &str = include_str!("../data/params/vpatient_params.csv");
const EMBEDDED_QUEST: &str = include_str!("../data/params/Quest.csv");
const EMBEDDED_SENSOR: &str = include_str!("../data/params/sensor_params.csv");
const EMBEDDED_PUMP: &str = include_str!("../data/params/pump_params.csv");

/// A CGM sensor model (`sensor_params.csv`).
#[derive(Debug, Clone, PartialEq)]
pub struct SensorParams {
    /// Sensor name, e.g. `Dexcom`.
    pub name: String,
    /// Partial autocorrelation of the 15-minute noise process.
    pub pacf: f64,
    /// Johnson SU gamma.
    pub gamma: f64,
    /// Johnson SU lambda (scale), mg/dL.
    pub lambda: f64,
    /// Johnson SU delta.
    pub delta: f64,
    /// Johnson SU xi (location), mg/dL.
    pub xi: f64,
    /// Sample time, minutes.
    pub sample_time_min: f64,
    /// Lowest reading, mg/dL.
    pub min_mg_dl: f64,
    /// Highest reading, mg/dL.
    pub max_mg_dl: f64,
}

/// An insulin pump model (`pump_params.csv`); limits in U/min, increments in pmol/min
/// exactly as simglucose applies them (PORTING.md §8).
#[derive(Debug, Clone, PartialEq)]
pub struct PumpParams {
    /// Pump name, e.g. `Insulet`.
    pub name: String,
    /// Minimum bolus rate, U/min.
    pub min_bolus_u_per_min: f64,
    /// Maximum bolus rate, U/min.
    pub max_bolus_u_per_min: f64,
    /// Bolus quantum, pmol/min (simglucose's unit quirk).
    pub inc_bolus_pmol_per_min: f64,
    /// Minimum basal rate, U/min.
    pub min_basal_u_per_min: f64,
    /// Maximum basal rate, U/min.
    pub max_basal_u_per_min: f64,
    /// Basal quantum, pmol/min (simglucose's unit quirk).
    pub inc_basal_pmol_per_min: f64,
}

/// All parameter tables, loaded once and shared.
#[derive(Debug, Clone)]
pub struct Catalog {
    patients: Vec<Arc<PatientParams>>,
    sensors: Vec<SensorParams>,
    pumps: Vec<PumpParams>,
    source: String,
}

/// A parsed CSV table with its origin, for error messages.
struct Table {
    path: PathBuf,
    headers: csv::StringRecord,
    rows: Vec<(u64, Vec<String>)>,
}

impl Table {
    fn parse(path: PathBuf, text: &str) -> Result<Self> {
        let mut reader = csv::ReaderBuilder::new().from_reader(text.as_bytes());
        let headers = reader.headers().map_err(|e| csv_error(&path, &e))?.clone();
        let mut rows = Vec::new();
        for record in reader.records() {
            let record = record.map_err(|e| csv_error(&path, &e))?;
            let line = record.position().map_or(0, |p| p.line());
            rows.push((line, record.iter().map(str::to_owned).collect()));
        }
        Ok(Self { path, headers, rows })
    }

    fn column(&self, name: &str) -> Result<usize> {
        let bad = |message: String| SimError::Csv { path: self.path.clone(), line: 1, message };
        crate::csv_format::column_position(&self.headers, name)
            .map_err(bad)?
            .ok_or_else(|| bad(format!("missing column '{name}'; is this the simglucose 0.2.11 table?")))
    }

    fn number(&self, row: &(u64, Vec<String>), col: usize) -> Result<f64> {
        let text = row.1[col].trim();
        let value: f64 = text.parse().map_err(|_| SimError::Csv {
            path: self.path.clone(),
            line: row.0,
            message: format!("column '{}' holds '{text}', not a number", &self.headers[col]),
        })?;
        if !value.is_finite() {
            return Err(SimError::Csv {
                path: self.path.clone(),
                line: row.0,
                message: format!("column '{}' is not finite ({text})", &self.headers[col]),
            });
        }
        Ok(value)
    }

    fn named(&self, row: &(u64, Vec<String>), name: &str) -> Result<f64> {
        let col = self.column(name)?;
        self.number(row, col)
    }
}

/// Turns a csv crate error into one that names the file and line.
pub(crate) fn csv_error(path: &Path, err: &csv::Error) -> SimError {
    let line = err.position().map_or(0, |p| p.line());
    let message = match err.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!(
            "the row has {len} fields but the header has {expected_len}; the file may be truncated or a field may hold an unquoted comma"
        ),
        _ => err.to_string(),
    };
    SimError::Csv { path: path.to_path_buf(), line, message }
}

impl Catalog {
    /// The tables compiled into the binary (copies of `sim-server/data/params`).
    pub fn embedded() -> Self {
        let dir = PathBuf::from("<embedded>/sim-server/data/params");
        Self::from_texts(&dir, EMBEDDED_VPATIENT, EMBEDDED_QUEST, EMBEDDED_SENSOR, EMBEDDED_PUMP)
            .expect("the embedded parameter tables are valid (checked by tests)")
    }

    /// Loads the four tables from `dir`.
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read_to_string(&path).map_err(|source| SimError::Io { path, source })
        };
        Self::from_texts(dir, &read(VPATIENT_FILE)?, &read(QUEST_FILE)?, &read(SENSOR_FILE)?, &read(PUMP_FILE)?)
    }

    fn from_texts(dir: &Path, vpatient: &str, quest: &str, sensor: &str, pump: &str) -> Result<Self> {
        let vpatient = Table::parse(dir.join(VPATIENT_FILE), vpatient)?;
        let quest = Table::parse(dir.join(QUEST_FILE), quest)?;
        let patients = parse_patients(&vpatient, &quest)?;
        let sensors = parse_sensors(&Table::parse(dir.join(SENSOR_FILE), sensor)?)?;
        let pumps = parse_pumps(&Table::parse(dir.join(PUMP_FILE), pump)?)?;
        Ok(Self { patients, sensors, pumps, source: dir.display().to_string() })
    }

    /// Where the tables came from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// All patients in table order.
    pub fn patients(&self) -> &[Arc<PatientParams>] {
        &self.patients
    }

    /// One patient by name (`adult#003`; `adult_003` is accepted too), or a virtual twin
    /// identified from records (`twin:DIR`, `twin:DIR@K`: [`crate::twin`]).
    pub fn patient(&self, name: &str) -> Result<Arc<PatientParams>> {
        if name.trim().starts_with(crate::twin::PREFIX) {
            return crate::twin::load_member(name, &|base| self.patient(base));
        }
        let wanted = name.trim().replace('_', "#");
        self.patients
            .iter()
            .find(|p| p.name == wanted)
            .cloned()
            .ok_or_else(|| SimError::UnknownPatient { name: name.to_owned() })
    }

    /// A comma-separated list of patients; `all`, `adolescents`, `adults`, `children`
    /// expand to their cohorts.
    pub fn select(&self, list: &str) -> Result<Vec<Arc<PatientParams>>> {
        let mut out = Vec::new();
        for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let cohort = match item {
                "all" => Some(""),
                "adolescents" => Some("adolescent#"),
                "adults" => Some("adult#"),
                "children" => Some("child#"),
                _ => None,
            };
            match cohort {
                Some(prefix) => out.extend(self.patients.iter().filter(|p| p.name.starts_with(prefix)).cloned()),
                None => out.push(self.patient(item)?),
            }
        }
        if out.is_empty() {
            return Err(SimError::InvalidInput(format!(
                "no patients in '{list}': give names such as adult#003,child#004 or 'all'"
            )));
        }
        Ok(out)
    }

    /// A sensor by name.
    pub fn sensor(&self, name: &str) -> Result<SensorParams> {
        self.sensors.iter().find(|s| s.name == name).cloned().ok_or_else(|| SimError::UnknownDevice {
            kind: "sensor",
            name: name.to_owned(),
            available: self.sensors.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", "),
        })
    }

    /// A pump by name.
    pub fn pump(&self, name: &str) -> Result<PumpParams> {
        self.pumps.iter().find(|p| p.name == name).cloned().ok_or_else(|| SimError::UnknownDevice {
            kind: "pump",
            name: name.to_owned(),
            available: self.pumps.iter().map(|p| p.name.as_str()).collect::<Vec<_>>().join(", "),
        })
    }
}

fn parse_patients(table: &Table, quest: &Table) -> Result<Vec<Arc<PatientParams>>> {
    let name_col = table.column("Name")?;
    if table.headers.len() < 2 + N_STATES {
        return Err(SimError::Csv {
            path: table.path.clone(),
            line: 1,
            message: "fewer columns than the 13 initial states need".into(),
        });
    }
    let quest_name = quest.column("Name")?;
    let mut patients = Vec::with_capacity(table.rows.len());
    for (index, row) in table.rows.iter().enumerate() {
        let name = row.1[name_col].trim().to_owned();
        let mut initial_state = [0.0; N_STATES];
        // PORTING.md §1: the initial state is columns 2..14 by position (names hold spaces).
        for (i, x) in initial_state.iter_mut().enumerate() {
            *x = table.number(row, 2 + i)?;
        }
        let g = |n: &str| table.named(row, n);
        let model = ModelParams {
            body_weight_kg: g("BW")?,
            kabs: g("kabs")?,
            kmax: g("kmax")?,
            kmin: g("kmin")?,
            b: g("b")?,
            d: g("d")?,
            f: g("f")?,
            kp1: g("kp1")?,
            kp2: g("kp2")?,
            kp3: g("kp3")?,
            fsnc: g("Fsnc")?,
            ke1: g("ke1")?,
            ke2: g("ke2")?,
            k1: g("k1")?,
            k2: g("k2")?,
            vm0: g("Vm0")?,
            vmx: g("Vmx")?,
            km0: g("Km0")?,
            m1: g("m1")?,
            m2: g("m2")?,
            m4: g("m4")?,
            m30: g("m30")?,
            vi: g("Vi")?,
            p2u: g("p2u")?,
            ib: g("Ib")?,
            ki: g("ki")?,
            kd: g("kd")?,
            ka1: g("ka1")?,
            ka2: g("ka2")?,
            ksc: g("ksc")?,
            vg: g("Vg")?,
            u2ss: g("u2ss")?,
        };
        if model.body_weight_kg <= 0.0 || model.vg <= 0.0 || model.vi <= 0.0 {
            return Err(SimError::Csv {
                path: table.path.clone(),
                line: row.0,
                message: format!("{name}: BW, Vg and Vi must be positive"),
            });
        }
        let qrow = quest.rows.iter().find(|r| r.1[quest_name].trim() == name).ok_or_else(|| SimError::Csv {
            path: quest.path.clone(),
            line: 0,
            message: format!("no row for patient {name}; every patient of {} needs CR and CF", table.path.display()),
        })?;
        patients.push(Arc::new(PatientParams {
            name,
            index,
            model,
            initial_state,
            carb_ratio_g_per_u: quest.named(qrow, "CR")?,
            correction_factor_mg_dl_per_u: quest.named(qrow, "CF")?,
            age_years: quest.named(qrow, "Age")?,
            total_daily_insulin_u: quest.named(qrow, "TDI")?,
        }));
    }
    Ok(patients)
}

fn parse_sensors(table: &Table) -> Result<Vec<SensorParams>> {
    let name = table.column("Name")?;
    table
        .rows
        .iter()
        .map(|row| {
            let g = |n: &str| table.named(row, n);
            Ok(SensorParams {
                name: row.1[name].trim().to_owned(),
                pacf: g("PACF")?,
                gamma: g("gamma")?,
                lambda: g("lambda")?,
                delta: g("delta")?,
                xi: g("xi")?,
                sample_time_min: g("sample_time")?,
                min_mg_dl: g("min")?,
                max_mg_dl: g("max")?,
            })
        })
        .collect()
}

fn parse_pumps(table: &Table) -> Result<Vec<PumpParams>> {
    let name = table.column("Name")?;
    table
        .rows
        .iter()
        .map(|row| {
            let g = |n: &str| table.named(row, n);
            Ok(PumpParams {
                name: row.1[name].trim().to_owned(),
                min_bolus_u_per_min: g("min_bolus")?,
                max_bolus_u_per_min: g("max_bolus")?,
                inc_bolus_pmol_per_min: g("inc_bolus")?,
                min_basal_u_per_min: g("min_basal")?,
                max_basal_u_per_min: g("max_basal")?,
                inc_basal_pmol_per_min: g("inc_basal")?,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_tables_hold_thirty_patients_in_order() {
        let c = Catalog::embedded();
        assert_eq!(c.patients().len(), 30);
        assert_eq!(c.patients()[0].name, "adolescent#001");
        assert_eq!(c.patients()[12].name, "adult#003");
        assert_eq!(c.patients()[29].name, "child#010");
        let p = c.patient("adult_003").expect("alias");
        assert!((p.model.body_weight_kg - 81.631).abs() < 1e-12);
        assert!((p.basal_u_per_min() - 0.023755205833326954).abs() < 1e-15);
        assert_eq!(p.carb_ratio_g_per_u, 9.0);
    }

    #[test]
    fn initial_state_is_the_documented_steady_state() {
        // PORTING.md §1: x0 = [0,0,0,Gpb,Gtb,Ipb,0,Ib,Ib,Ilb,isc1ss,isc2ss,Gpb]; Gsub(0) = Gb.
        for p in Catalog::embedded().patients() {
            assert_eq!(p.initial_state[0..3], [0.0, 0.0, 0.0]);
            assert_eq!(p.initial_state[6], 0.0);
            assert_eq!(p.initial_state[3], p.initial_state[12]);
            assert_eq!(p.initial_state[7], p.model.ib);
        }
    }

    #[test]
    fn unknown_patient_and_missing_dir_are_clear_errors() {
        let c = Catalog::embedded();
        let e = c.patient("adult#011").unwrap_err().to_string();
        assert!(e.contains("unknown patient 'adult#011'"), "{e}");
        let e = Catalog::from_dir(Path::new("/nonexistent/params")).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/params/vpatient_params.csv"), "{e}");
        assert!(c.select("").is_err());
        assert_eq!(c.select("all").map(|v| v.len()).ok(), Some(30));
        assert_eq!(c.select("children,adult#001").map(|v| v.len()).ok(), Some(11));
    }

    #[test]
    fn sensors_and_pumps() {
        let c = Catalog::embedded();
        let s = c.sensor("Dexcom").expect("dexcom");
        assert_eq!(s.sample_time_min, 3.0);
        assert_eq!(c.pump("Insulet").map(|p| p.max_basal_u_per_min).ok(), Some(30.0));
        assert!(c.sensor("Libre").unwrap_err().to_string().contains("Dexcom"));
    }
}
