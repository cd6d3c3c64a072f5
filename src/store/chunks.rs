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
    /// What the chunk is, where its index alone does not say (a round of a `target: "held"`
    /// job), as its coordinator stored it.
    pub spec: Option<String>,
}

/// Where a job's chunks stand.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkCounts {
    /// Chunks in all.
    pub total: u64,
    /// Chunks with a stored result.
    pub done: u64,
    /// Progress units done over all chunks (each chunk's as its worker last reported it).
    pub progress: u64,
    /// The error of the first chunk (by index) that failed, as its worker stored it.
    pub failure: Option<String>,
}

/// The chunks of every job, for the metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChunkTotals {
    /// Chunks waiting to be claimed.
    pub queued: u64,
    /// Chunks claimed now.
    pub claimed: u64,
    /// Chunks with a stored result.
    pub done: u64,
    /// Claims in all.
    pub claims: u64,
    /// Claims of a chunk whose earlier lease had run out (its worker died or stalled).
    pub lease_expiries: u64,
}

impl Store {
    /// Adds `count` chunks (indices 0..count) to job `job`, waiting to be claimed, in one
    /// transaction; chunks the job has already are kept as they are (a coordinator started
    /// again after a restart finds the work done so far).
    pub fn insert_chunks(&self, job: &str, count: u64) -> Result<()> {
        self.insert_chunk_specs(job, 0, &vec![None; count as usize])
    }

    /// Adds chunks `first..first + specs.len()` to job `job` with their specs, as
    /// [`Store::insert_chunks`] does.
    pub fn insert_chunk_specs(
        &self,
        job: &str,
        first: u64,
        specs: &[Option<String>],
    ) -> Result<()> {
        let queued_at = now();
        self.db.transaction(|tx| {
            for (index, spec) in (first..).zip(specs) {
                tx.execute(
                    "INSERT INTO chunks (job, idx, status, queued_at, spec) \
                     VALUES ($1, $2, 'queued', $3, $4) ON CONFLICT (job, idx) DO NOTHING",
                    &[
                        job.into(),
                        index.into(),
                        queued_at.into(),
                        spec.as_deref().into(),
                    ],
                )?;
            }
            Ok(())
        })
    }

    /// Claims a chunk for `owner` until `lease_s` seconds from now: the one whose lease ran
    /// out longest ago, else the oldest waiting; `None` when there is neither. Each is one
    /// indexed statement (status, then lease end or queue order).
    pub fn claim_chunk(&self, owner: &str, lease_s: f64) -> Result<Option<ChunkClaim>> {
        self.claim_chunk_where(owner, lease_s, None)
    }

    /// As [`Store::claim_chunk`], among `job`'s chunks only (a worker that has the job's
    /// models and setup loaded goes on with the job).
    pub fn claim_chunk_of(
        &self,
        owner: &str,
        lease_s: f64,
        job: &str,
    ) -> Result<Option<ChunkClaim>> {
        self.claim_chunk_where(owner, lease_s, Some(job))
    }

    fn claim_chunk_where(
        &self,
        owner: &str,
        lease_s: f64,
        job: Option<&str>,
    ) -> Result<Option<ChunkClaim>> {
        let skip_locked = if self.backend() == "postgres" {
            " FOR UPDATE SKIP LOCKED"
        } else {
            ""
        };
        let claim = |pick: &str, job_param: usize| {
            let of_job = match job {
                Some(_) => format!("job = ${job_param} AND "),
                None => String::new(),
            };
            format!(
                "UPDATE chunks SET status = 'claimed', lease_owner = $1, lease_until = $2, \
                 claims = claims + 1 WHERE (job, idx) = (SELECT job, idx FROM chunks \
                 WHERE {of_job}{pick} LIMIT 1{skip_locked}) RETURNING job, idx, claims, spec"
            )
        };
        let expired = claim(
            "status = 'claimed' AND lease_until < $3 ORDER BY lease_until",
            4,
        );
        let queued = claim("status = 'queued' ORDER BY queued_at, job, idx", 3);
        let at = now();
        let mut expired_params = vec![owner.into(), (at + lease_s).into(), at.into()];
        let mut queued_params = vec![owner.into(), (at + lease_s).into()];
        if let Some(job) = job {
            expired_params.push(job.into());
            queued_params.push(job.into());
        }
        self.db.with(|c| {
            let mut rows = c.query(&expired, &expired_params)?;
            if rows.is_empty() {
                rows = c.query(&queued, &queued_params)?;
            }
            rows.first()
                .map(|r| {
                    Ok(ChunkClaim {
                        job: r[0].text("job")?,
                        index: u64::try_from(r[1].int("idx")?).unwrap_or(0),
                        claims: u64::try_from(r[2].int("claims")?).unwrap_or(0),
                        spec: r[3].optional_text("spec")?,
                    })
                })
                .transpose()
        })
    }

    /// Extends `owner`'s lease on the chunk to `lease_s` seconds from now. False when the
    /// chunk is no longer `owner`'s (its lease ran out and another worker claimed it, or it
    /// is done): the worker should stop it.
    /// `progress` is the units of the chunk's work done so far. A cancelled chunk is no
    /// longer its worker's either.
    pub fn renew_chunk(
        &self,
        claim: &ChunkClaim,
        owner: &str,
        lease_s: f64,
        progress: u64,
    ) -> Result<bool> {
        self.db
            .with(|c| {
                c.execute(
                    "UPDATE chunks SET lease_until = $4, progress = $5 WHERE job = $1 \
                     AND idx = $2 AND lease_owner = $3 AND status = 'claimed'",
                    &[
                        (&claim.job).into(),
                        claim.index.into(),
                        owner.into(),
                        (now() + lease_s).into(),
                        progress.into(),
                    ],
                )
            })
            .map(|n| n == 1)
    }

    /// Puts `owner`'s chunk back in the queue as if this claim had not happened (a worker
    /// that stops of its own accord, not a crash): true when it was `owner`'s.
    pub fn release_chunk(&self, claim: &ChunkClaim, owner: &str) -> Result<bool> {
        self.db
            .with(|c| {
                c.execute(
                    "UPDATE chunks SET status = 'queued', lease_owner = NULL, lease_until = NULL, \
                     claims = claims - 1 WHERE job = $1 AND idx = $2 AND lease_owner = $3 \
                     AND status = 'claimed'",
                    &[(&claim.job).into(), claim.index.into(), owner.into()],
                )
            })
            .map(|n| n == 1)
    }

    /// Stores that the chunk failed with `error` (text the job's coordinator reads back),
    /// unless it is done: true when this call stored it.
    pub fn fail_chunk(&self, claim: &ChunkClaim, error: &str) -> Result<bool> {
        self.db
            .with(|c| {
                c.execute(
                    "UPDATE chunks SET status = 'failed', error = $3 \
                     WHERE job = $1 AND idx = $2 AND status IN ('queued', 'claimed')",
                    &[(&claim.job).into(), claim.index.into(), error.into()],
                )
            })
            .map(|n| n == 1)
    }

    /// Cancels `job`'s chunks that are not done: none is claimed again, and the workers
    /// holding one find at their next renewal that it is no longer theirs. Returns how many.
    pub fn cancel_chunks(&self, job: &str) -> Result<u64> {
        self.db.with(|c| {
            c.execute(
                "UPDATE chunks SET status = 'cancelled' WHERE job = $1 \
                 AND status IN ('queued', 'claimed')",
                &[job.into()],
            )
        })
    }

    /// The chunks of all jobs by status, with their claims and lease expiries.
    pub fn chunk_totals(&self) -> Result<ChunkTotals> {
        self.db.with(|c| {
            let mut by = |status: &str| {
                count(
                    c,
                    "SELECT COUNT(*) FROM chunks WHERE status = $1",
                    &[status.into()],
                )
            };
            let (queued, claimed, done) = (by("queued")?, by("claimed")?, by("done")?);
            let claims = count(
                c,
                "SELECT CAST(COALESCE(SUM(claims), 0) AS BIGINT) FROM chunks",
                &[],
            )?;
            let lease_expiries = count(
                c,
                "SELECT CAST(COALESCE(SUM(claims - 1), 0) AS BIGINT) FROM chunks WHERE claims > 1",
                &[],
            )?;
            Ok(ChunkTotals {
                queued,
                claimed,
                done,
                claims,
                lease_expiries,
            })
        })
    }

    /// Chunks each worker completed (by the owner name it claims under), by name.
    pub fn chunks_by_worker(&self) -> Result<Vec<(String, u64)>> {
        self.db.with(|c| {
            c.query(
                "SELECT lease_owner, COUNT(*) FROM chunks WHERE status = 'done' \
                 AND lease_owner IS NOT NULL GROUP BY lease_owner ORDER BY lease_owner",
                &[],
            )?
            .iter()
            .map(|r| {
                Ok((
                    r[0].text("lease_owner")?,
                    u64::try_from(r[1].int("count")?).unwrap_or(0),
                ))
            })
            .collect()
        })
    }

    /// Stores the chunk's result (text) unless one is stored already or the chunk was
    /// cancelled or failed: true when this call stored it. A worker whose lease ran out may still complete: the chunk is
    /// deterministic, so whichever completion comes first is the chunk's bytes.
    /// `progress` is the units of work the chunk held.
    pub fn complete_chunk(&self, claim: &ChunkClaim, result: &str, progress: u64) -> Result<bool> {
        self.db
            .with(|c| {
                c.execute(
                    "UPDATE chunks SET status = 'done', result = $3, progress = $4 \
                     WHERE job = $1 AND idx = $2 AND status IN ('queued', 'claimed')",
                    &[
                        (&claim.job).into(),
                        claim.index.into(),
                        result.into(),
                        progress.into(),
                    ],
                )
            })
            .map(|n| n == 1)
    }

    /// How many of `job`'s chunks there are, how many are done, their progress and the
    /// first failure.
    pub fn chunk_counts(&self, job: &str) -> Result<ChunkCounts> {
        self.db.with(|c| {
            let failure = c
                .query(
                    "SELECT error FROM chunks WHERE job = $1 AND status = 'failed' \
                     ORDER BY idx LIMIT 1",
                    &[job.into()],
                )?
                .first()
                .map(|r| r[0].optional_text("error"))
                .transpose()?
                .flatten();
            Ok(ChunkCounts {
                progress: count(
                    c,
                    "SELECT CAST(COALESCE(SUM(progress), 0) AS BIGINT) FROM chunks WHERE job = $1",
                    &[job.into()],
                )?,
                failure,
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
    use crate::store::test_places::places;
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
                                assert!(store.complete_chunk(&claim, &result, 0).unwrap());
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
                    done: 25,
                    progress: 0,
                    failure: None,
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
            assert!(!store.renew_chunk(&first, "dead", 30.0, 0).unwrap());
            assert!(store.renew_chunk(&again, "alive", 30.0, 3).unwrap());
            let other = store.claim_chunk("third", 30.0).unwrap().unwrap();
            assert_eq!(other.index, 1, "the renewed chunk 0 was claimed again");
            assert!(store.claim_chunk("fourth", 30.0).unwrap().is_none());
            assert!(store.complete_chunk(&again, "bytes", 0).unwrap());
            assert!(!store.complete_chunk(&first, "bytes", 0).unwrap());
            assert_eq!(store.chunk_claims("j").unwrap(), vec![2, 1]);
            assert_eq!(
                store.chunk_results("j").unwrap(),
                vec![Some("bytes".to_string()), None]
            );
        }
    }

    /// A cancelled job's chunks are not claimed, their holder cannot renew or complete
    /// them; a failed chunk's error is the job's failure; a released chunk is claimed again
    /// without counting the released claim; a job inserted again keeps its chunks; progress
    /// sums over the chunks; the totals count the claims and the lease expiries.
    #[test]
    fn cancelled_failed_and_released_chunks_end_as_their_worker_and_job_expect() {
        for place in places() {
            let store = place.open().unwrap();
            store.insert_chunks("c", 3).unwrap();
            let held = store.claim_chunk("w1", 30.0).unwrap().unwrap();
            assert!(store.renew_chunk(&held, "w1", 30.0, 5).unwrap());
            assert_eq!(store.chunk_counts("c").unwrap().progress, 5);
            assert_eq!(store.cancel_chunks("c").unwrap(), 3);
            assert!(!store.renew_chunk(&held, "w1", 30.0, 6).unwrap());
            assert!(!store.complete_chunk(&held, "late", 0).unwrap());
            assert!(store.claim_chunk("w2", 30.0).unwrap().is_none());

            store.insert_chunks("f", 2).unwrap();
            let a = store.claim_chunk("w1", 30.0).unwrap().unwrap();
            let b = store.claim_chunk("w2", 30.0).unwrap().unwrap();
            assert!(store.complete_chunk(&a, "part", 0).unwrap());
            assert!(store.fail_chunk(&b, "{\"kind\":\"invalid_hand\"}").unwrap());
            assert!(
                !store.fail_chunk(&a, "too late").unwrap(),
                "a done chunk failed"
            );
            let counts = store.chunk_counts("f").unwrap();
            assert_eq!(
                (counts.done, counts.failure.as_deref()),
                (1, Some("{\"kind\":\"invalid_hand\"}"))
            );

            store.insert_chunks("r", 1).unwrap();
            let first = store.claim_chunk("w1", 30.0).unwrap().unwrap();
            assert!(
                !store.release_chunk(&first, "w2").unwrap(),
                "not w2's to release"
            );
            assert!(store.release_chunk(&first, "w1").unwrap());
            let again = store.claim_chunk("w2", 30.0).unwrap().unwrap();
            assert_eq!((again.index, again.claims), (0, 1));
            assert!(store.complete_chunk(&again, "r0", 0).unwrap());
            store.insert_chunks("r", 1).unwrap();
            assert_eq!(store.chunk_results("r").unwrap(), vec![Some("r0".into())]);

            store.insert_chunks("e", 1).unwrap();
            let _dead = store.claim_chunk("dead", -1.0).unwrap().unwrap();
            let _alive = store.claim_chunk("alive", 30.0).unwrap().unwrap();
            assert_eq!(
                store.chunk_totals().unwrap(),
                ChunkTotals {
                    queued: 0,
                    claimed: 1,
                    done: 2,
                    claims: 6,
                    lease_expiries: 1,
                }
            );
            assert_eq!(
                store.chunks_by_worker().unwrap(),
                vec![("w1".to_string(), 1), ("w2".to_string(), 1)]
            );
        }
    }

    /// A claim among one job's chunks takes only that job's, an expired one first, and none
    /// when the job has none waiting, though others do.
    #[test]
    fn a_claim_of_one_job_takes_only_its_chunks() {
        for place in places() {
            let store = place.open().unwrap();
            store.insert_chunks("x", 2).unwrap();
            store.insert_chunks("y", 2).unwrap();
            let y0 = store.claim_chunk_of("w", -1.0, "y").unwrap().unwrap();
            assert_eq!((y0.job.as_str(), y0.index), ("y", 0));
            let again = store.claim_chunk_of("v", 30.0, "y").unwrap().unwrap();
            assert_eq!((again.index, again.claims), (0, 2), "the expired one first");
            let y1 = store.claim_chunk_of("v", 30.0, "y").unwrap().unwrap();
            assert_eq!(y1.index, 1);
            assert!(store.claim_chunk_of("v", 30.0, "y").unwrap().is_none());
            let x = store.claim_chunk("v", 30.0).unwrap().unwrap();
            assert_eq!(x.job, "x");
        }
    }
}
