//! The paper's Table III, as data: what `swarm table` sets beside its own numbers.

use super::ExperimentError;
use crate::options::AlgorithmArg;

/// The table as printed (see the comments at the top of the file).
const TABLE_III: &str = include_str!("paper_table3.csv");

/// One cell of the paper's table.
#[derive(Clone, Debug, PartialEq)]
pub struct PaperCell {
    /// The experiment's number in the table (1-5).
    pub experiment: u8,
    /// Our scenario for it.
    pub scenario: String,
    /// `orca` or `orca-fl`.
    pub algorithm: AlgorithmArg,
    /// m/s.
    pub vmax: f32,
    /// Steps until every robot arrived; `None` where the paper printed "-".
    pub steps: Option<u32>,
    /// The "elapsed time" printed (s): its simulator's wall-clock time, not steps x dt.
    pub elapsed_s: Option<f64>,
    /// Collisions.
    pub collisions: u32,
}

/// Every cell of the paper's table, in its order.
pub fn table_iii() -> Result<Vec<PaperCell>, ExperimentError> {
    let mut cells = Vec::new();
    let mut lines = TABLE_III
        .lines()
        .enumerate()
        .filter(|(_, line)| !line.starts_with('#') && !line.trim().is_empty());
    lines.next(); // the header
    for (number, line) in lines {
        let bad = |what: &'static str| ExperimentError::PaperTable { line: number + 1, what };
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let [experiment, scenario, algorithm, vmax, steps, elapsed, collisions] = fields[..] else {
            return Err(bad("expected 7 fields"));
        };
        cells.push(PaperCell {
            experiment: experiment.parse().map_err(|_| bad("experiment"))?,
            scenario: scenario.to_string(),
            algorithm: match algorithm {
                "orca" => AlgorithmArg::Orca,
                "orca-fl" => AlgorithmArg::OrcaFl,
                _ => return Err(bad("algorithm")),
            },
            vmax: vmax.parse().map_err(|_| bad("vmax"))?,
            steps: optional(steps).map(str::parse).transpose().map_err(|_| bad("steps"))?,
            elapsed_s: optional(elapsed)
                .map(str::parse)
                .transpose()
                .map_err(|_| bad("elapsed"))?,
            collisions: collisions.parse().map_err(|_| bad("collisions"))?,
        });
    }
    Ok(cells)
}

/// `None` for an empty field.
fn optional(text: &str) -> Option<&str> {
    (!text.is_empty()).then_some(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_has_its_thirty_cells_once_each() {
        let cells = table_iii().unwrap();
        assert_eq!(cells.len(), 30);
        for experiment in 1..=5 {
            for vmax in [10.0, 20.0, 30.0] {
                for algorithm in [AlgorithmArg::Orca, AlgorithmArg::OrcaFl] {
                    let matching = cells
                        .iter()
                        .filter(|cell| {
                            cell.experiment == experiment && cell.vmax == vmax && cell.algorithm == algorithm
                        })
                        .count();
                    assert_eq!(matching, 1, "experiment {experiment}, {vmax} m/s, {algorithm:?}");
                }
            }
        }
    }

    #[test]
    fn cells_read_as_printed() {
        let cells = table_iii().unwrap();
        let blocks_fl_10 = cells
            .iter()
            .find(|cell| cell.scenario == "blocks" && cell.algorithm == AlgorithmArg::OrcaFl && cell.vmax == 10.0)
            .unwrap();
        assert_eq!(
            (blocks_fl_10.steps, blocks_fl_10.elapsed_s, blocks_fl_10.collisions),
            (Some(408), Some(216.1), 104)
        );
        let pillars_orca_30 = cells
            .iter()
            .find(|cell| cell.scenario == "pillars" && cell.algorithm == AlgorithmArg::Orca && cell.vmax == 30.0)
            .unwrap();
        assert_eq!((pillars_orca_30.steps, pillars_orca_30.collisions), (None, 101));
    }
}
