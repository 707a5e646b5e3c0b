//! One exchange of messages between two units.

use sortfirst_comm::{CommError, Communicator};

/// One exchange with `partner` under `tag`: sends `out` unless it is `None`, and receives one
/// message if `expect` (both ends know what travels, so neither waits for a message that is not
/// sent). The lower rank sends first, the higher receives first, so blocking sends (MPI
/// standard mode) cannot deadlock: a sequence of exchanges in which every unit meets its
/// partners in the same order of pairs (a round-robin tournament, or pairs in lexicographic
/// order) always has a pair that can proceed.
pub fn pair_exchange(
    comm: &dyn Communicator,
    partner: usize,
    tag: u32,
    out: Option<&[u8]>,
    expect: bool,
) -> Result<Option<Vec<u8>>, CommError> {
    let send = || match out {
        Some(data) => comm.send(partner, tag, data),
        None => Ok(()),
    };
    let recv = || if expect { comm.recv(partner, tag).map(Some) } else { Ok(None) };
    if comm.rank() < partner {
        send()?;
        recv()
    } else {
        let got = recv()?;
        send()?;
        Ok(got)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sortfirst_comm::run_sequential;

    #[test]
    fn every_pair_exchanges_in_lexicographic_order_without_deadlock() {
        // The sequential backend detects a deadlock instead of hanging.
        let outcomes = run_sequential(5, |comm: &dyn Communicator| {
            let me = comm.rank();
            let mut got = Vec::new();
            for peer in (0..comm.size()).filter(|&p| p != me) {
                // Odd ranks send nothing; everyone expects only from even ranks.
                let out = me.is_multiple_of(2).then(|| vec![me as u8; me + 1]);
                got.push(pair_exchange(comm, peer, 7, out.as_deref(), peer.is_multiple_of(2))?);
            }
            Ok::<_, CommError>(got)
        });
        for (me, o) in outcomes.into_iter().enumerate() {
            let got = o.result.unwrap();
            let peers: Vec<usize> = (0..5).filter(|&p| p != me).collect();
            for (g, p) in got.iter().zip(peers) {
                assert_eq!(
                    g.as_deref(),
                    p.is_multiple_of(2).then(|| vec![p as u8; p + 1]).as_deref(),
                    "unit {me} from {p}"
                );
            }
        }
    }
}
