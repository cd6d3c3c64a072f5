//! The chunks a job is split into so that many workers share it: each a range of the job's
//! work (chains to synthesize, grasps to validate), claimed by one worker at a time under a
//! lease it renews while it works. A chunk whose lease expired (its worker died) is claimed
//! again; chunks are deterministic, so the first completion is stored and any later one, of
//! the same bytes, is not.
//!
//! On PostgreSQL a claim is one statement that skips the rows other claims hold
//! (`FOR UPDATE SKIP LOCKED`), so workers never wait on each other; SQLite has one writer at
//! a time, which makes the same statement exclusive without it.

use crate::error::Result;

use super::sql::Value;
use super::{Store, count, now};

/// A chunk a worker holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkClaim {
    /// The job's id.
    pub job: String,
    /// The chunk's index within the job (0-based).
    pub index: u64,
    /// How many times the chunk has been claimed, this claim included (more than 1 after a
    /// lease expired).
    pub claims: u64,
}

/// Where a job's chunks stand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkCounts {
    /// Chunks in all.
    pub total: u64,
    /// Chunks with a stored result.
    pub done: u64,
}

impl Store {
    /// Adds `count` chunks (indices 0..count) to job `job`, waiting to be claimed, in one
    /// transaction.
    pub fn insert_chunks(&self, job: &str, count: u64) -> Result<()> {
        let queued_at = now();
        self.db.transaction(|tx| {
            for index in 0..count {
                tx.execute(
                    "INSERT INTO chunks (job, idx, status, queued_at) VALUES ($1, $2, 'queued', $3)",
                    &[job.into(), index.into(), queued_at.into()],
                )?;
            }
            Ok(())
        })
    }

    /// Claims a chunk for `owner` until `lease_s` seconds from now: the one whose lease ran
    /// out longest ago, else the oldest waiting; `None` when there is neither. Each is one
    /// indexed statement (status, then lease end or queue order).
    pub fn claim_chunk(&self, owner: &str, lease_s: f64) -> Result<Option<ChunkClaim>> {
        let skip_locked = if self.backend() == "postgres" {
            " FOR UPDATE SKIP LOCKED"
        } else {
            ""
        };
        let claim = |pick: &str| {
            format!(
                "UPDATE chunks SET status = 'claimed', lease_owner = $1, lease_until = $2, \
                 claims = claims + 1 WHERE (job, idx) = (SELECT job, idx FROM chunks \
                 WHERE {pick} LIMIT 1{skip_locked}) RETURNING job, idx, claims"
            )
        };
        let expired = claim("status = 'claimed' AND lease_until < $3 ORDER BY lease_until");
        let queued = claim("status = 'queued' ORDER BY queued_at, job, idx");
        let at = now();
        let params = [owner.into(), (at + lease_s).into(), at.into()];
        self.db.with(|c| {
            let mut rows = c.query(&expired, &params)?;
            if rows.is_empty() {
                rows = c.query(&queued, &params[..2])?;
            }
            rows.first()
                .map(|r| {
                    Ok(ChunkClaim {
                        job: r[0].text("job")?,
                        index: u64::try_from(r[1].int("idx")?).unwrap_or(0),
                        claims: u64::try_from(r[2].int("claims")?).unwrap_or(0),
                    })
                })
                .transpose()
        })
    }

    /// Extends `owner`'s lease on the chunk to `lease_s` seconds from now. False when the
    /// chunk is no longer `owner`'s (its lease ran out and another worker claimed it, or it
    /// is done): the worker should stop it.
    pub fn renew_chunk(&self, claim: &ChunkClaim, owner: &str, lease_s: f64) -> Result<bool> {
        self.db
            .with(|c| {
                c.execute(
                    "UPDATE chunks SET lease_until = $4 WHERE job = $1 AND idx = $2 \
                     AND lease_owner = $3 AND status = 'claimed'",
                    &[
                        (&claim.job).into(),
                        claim.index.into(),
                        owner.into(),
                        (now() + lease_s).into(),
                    ],
                )
            })
            .map(|n| n == 1)
    }

    /// Stores the chunk's result (text) unless one is stored already: true when this call
    /// stored it. A worker whose lease ran out may still complete: the chunk is
    /// deterministic, so whichever completion comes first is the chunk's bytes.
    pub fn complete_chunk(&self, claim: &ChunkClaim, result: &str) -> Result<bool> {
        self.db
            .with(|c| {
                c.execute(
                    "UPDATE chunks SET status = 'done', result = $3 \
                     WHERE job = $1 AND idx = $2 AND status <> 'done'",
                    &[(&claim.job).into(), claim.index.into(), result.into()],
                )
            })
            .map(|n| n == 1)
    }

    /// How many of `job`'s chunks there are and how many are done.
    pub fn chunk_counts(&self, job: &str) -> Result<ChunkCounts> {
        self.db.with(|c| {
            Ok(ChunkCounts {
                total: count(
                    c,
                    "SELECT COUNT(*) FROM chunks WHERE job = $1",
                    &[job.into()],
                )?,
                done: count(
                    c,
                    "SELECT COUNT(*) FROM chunks WHERE job = $1 AND status = 'done'",
                    &[job.into()],
                )?,
            })
        })
    }

    /// The stored results of `job`'s chunks in index order (`None` for a chunk not done).
    pub fn chunk_results(&self, job: &str) -> Result<Vec<Option<String>>> {
        self.db.with(|c| {
            c.query(
                "SELECT result FROM chunks WHERE job = $1 ORDER BY idx",
                &[Value::from(job)],
            )?
            .iter()
            .map(|r| r[0].optional_text("result"))
            .collect()
        })
    }

    /// How many times each of `job`'s chunks was claimed, in index order.
    pub fn chunk_claims(&self, job: &str) -> Result<Vec<u64>> {
        self.db.with(|c| {
            c.query(
                "SELECT claims FROM chunks WHERE job = $1 ORDER BY idx",
                &[Value::from(job)],
            )?
            .iter()
            .map(|r| r[0].int("claims").map(|n| u64::try_from(n).unwrap_or(0)))
            .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::store::test_places::places;
    use std::collections::BTreeSet;

    /// Four workers, each on its own connection, claim and complete 40 chunks of two jobs:
    /// every chunk is claimed once and stored once, and the jobs' counts say done.
    #[test]
    fn concurrent_claims_take_each_chunk_once() {
        for place in places() {
            let store = place.open().unwrap();
            store.insert_chunks("a", 25).unwrap();
            store.insert_chunks("b", 15).unwrap();
            let taken: Vec<Vec<(String, u64)>> = std::thread::scope(|scope| {
                let workers: Vec<_> = (0..4)
                    .map(|w| {
                        let place = &place;
                        scope.spawn(move || {
                            let store = place.open().unwrap();
                            let owner = format!("worker-{w}");
                            let mut taken = Vec::new();
                            while let Some(claim) = store.claim_chunk(&owner, 30.0).unwrap() {
                                assert_eq!(claim.claims, 1, "{claim:?}");
                                let result = format!("{}:{}", claim.job, claim.index);
                                assert!(store.complete_chunk(&claim, &result).unwrap());
                                taken.push((claim.job, claim.index));
                            }
                            taken
                        })
                    })
                    .collect();
                workers.into_iter().map(|w| w.join().unwrap()).collect()
            });
            let all: Vec<(String, u64)> = taken.into_iter().flatten().collect();
            let distinct: BTreeSet<_> = all.iter().cloned().collect();
            assert_eq!((all.len(), distinct.len()), (40, 40));
            assert_eq!(
                store.chunk_counts("a").unwrap(),
                ChunkCounts {
                    total: 25,
                    done: 25
                }
            );
            let results = store.chunk_results("b").unwrap();
            assert_eq!(results.len(), 15);
            for (i, r) in results.iter().enumerate() {
                assert_eq!(r.as_deref(), Some(format!("b:{i}").as_str()));
            }
        }
    }

    /// A worker's lease runs out (it died): the chunk is claimed again, by another worker,
    /// the second claim counted; the dead worker can no longer renew it, and of the two
    /// completions only the first is stored. A renewed lease keeps the chunk from others.
    #[test]
    fn an_expired_lease_is_claimed_again_and_the_chunk_stored_once() {
        for place in places() {
            let store = place.open().unwrap();
            store.insert_chunks("j", 2).unwrap();
            let first = store.claim_chunk("dead", -1.0).unwrap().unwrap();
            assert_eq!((first.index, first.claims), (0, 1));
            let again = store.claim_chunk("alive", 30.0).unwrap().unwrap();
            assert_eq!((again.job.as_str(), again.index, again.claims), ("j", 0, 2));
            assert!(!store.renew_chunk(&first, "dead", 30.0).unwrap());
            assert!(store.renew_chunk(&again, "alive", 30.0).unwrap());
            let other = store.claim_chunk("third", 30.0).unwrap().unwrap();
            assert_eq!(other.index, 1, "the renewed chunk 0 was claimed again");
            assert!(store.claim_chunk("fourth", 30.0).unwrap().is_none());
            assert!(store.complete_chunk(&again, "bytes").unwrap());
            assert!(!store.complete_chunk(&first, "bytes").unwrap());
            assert_eq!(store.chunk_claims("j").unwrap(), vec![2, 1]);
            assert_eq!(
                store.chunk_results("j").unwrap(),
                vec![Some("bytes".to_string()), None]
            );
        }
    }
}
