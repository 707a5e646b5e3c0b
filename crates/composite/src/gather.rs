//! Every unit's statistics record at rank 0.

use serde::de::DeserializeOwned;
use serde::Serialize;
use sortfirst_comm::{CommError, Communicator};

/// Why the records could not be gathered.
#[derive(Debug, thiserror::Error)]
pub enum GatherError {
    #[error(transparent)]
    Comm(#[from] CommError),
    /// Unit `from` sent a record that does not parse.
    #[error("unit {from} sent a malformed record: {why}")]
    Malformed { from: usize, why: String },
}

/// Gathers every unit's `record` (as JSON) at rank 0: `Some(records by rank)` there, `None`
/// elsewhere. Reporting, outside any timed stage: the traffic it makes is taken off the
/// communicator's statistics (`take_stats`) so that no stage counts it.
pub fn gather_records<T: Serialize + DeserializeOwned>(
    comm: &dyn Communicator,
    record: &T,
) -> Result<Option<Vec<T>>, GatherError> {
    let gathered = comm.gather(&serde_json::to_vec(record).expect("records serialise"), 0);
    comm.take_stats();
    let Some(records) = gathered? else {
        return Ok(None);
    };
    records
        .iter()
        .enumerate()
        .map(|(from, r)| serde_json::from_slice(r).map_err(|e| GatherError::Malformed { from, why: e.to_string() }))
        .collect::<Result<Vec<T>, _>>()
        .map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;
    use sortfirst_comm::run_threads;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Record {
        rank: usize,
        ms: f64,
    }

    #[test]
    fn records_arrive_at_rank_0_in_rank_order() {
        let outcomes = run_threads(4, |comm: &dyn Communicator| {
            let got = gather_records(comm, &Record { rank: comm.rank(), ms: comm.rank() as f64 * 1.5 })
                .map_err(|e| CommError::Backend(e.to_string()))?;
            assert_eq!(comm.take_stats().messages_sent, 0, "the gather is not counted");
            Ok::<_, CommError>(got)
        });
        let results: Vec<_> = outcomes.into_iter().map(|o| o.result.unwrap()).collect();
        let want: Vec<Record> = (0..4).map(|r| Record { rank: r, ms: r as f64 * 1.5 }).collect();
        assert_eq!(results[0].as_ref(), Some(&want));
        assert!(results[1..].iter().all(|r| r.is_none()));
    }
}
