//! The work queue of a distributed evaluation: episodes are pulled by workers under leases. A
//! lease ends when its worker hands in a result, when the worker's liveliness token disappears,
//! or when it is not renewed in time; then the episode is open again for any worker. A result is
//! accepted once per episode, from whichever lease delivers it first, so no episode is lost or
//! counted twice whatever the order of deaths, restarts and late deliveries.
//!
//! A result counts only under a lease its worker was granted: lease numbers are unpredictable
//! (a keyed hash, keyed afresh in every book), so a worker cannot hand in under a lease it was not
//! given, and a lease names its worker, so one worker cannot hand in under another's.
//!
//! Pure state: the coordinator maps Zenoh queries onto these calls, with the clock passed in.

use std::collections::HashMap;
use std::hash::BuildHasher;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, PartialEq, Eq)]
enum State {
    Open,
    Leased {
        lease: u64,
        worker: String,
        expires: Instant,
    },
    Done,
}

/// What a worker asking for work gets.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Grant {
    /// Fly episode `index` under `lease`.
    Granted { index: usize, lease: u64 },
    /// Every open episode is leased: ask again later.
    Wait,
    /// Every episode is done.
    Done,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accept {
    /// The episode's first result: record it.
    Accepted { index: usize },
    /// The episode already has a result.
    Duplicate,
    /// No lease of this book has that number.
    Unknown,
    /// The lease was granted to another worker.
    Forged,
}

/// Episodes `0..n` with their scenes (a worker is given an episode of the scene it flew last
/// when there is one, so it rarely regenerates a city).
#[derive(Debug)]
pub struct LeaseBook {
    states: Vec<State>,
    scenes: Vec<u32>,
    ttl: Duration,
    /// Counts the leases granted; hashed with `lease_keys` into the next lease number.
    granted: u64,
    lease_keys: std::collections::hash_map::RandomState,
    /// Lease number -> episode index and worker, for every lease ever granted.
    leases: HashMap<u64, (usize, String)>,
    last_scene: HashMap<String, u32>,
    done: usize,
    /// Leases taken back from workers that vanished or went silent.
    pub reclaimed: u64,
}

impl LeaseBook {
    pub fn new(scenes: Vec<u32>, ttl: Duration) -> Self {
        Self {
            states: vec![State::Open; scenes.len()],
            scenes,
            ttl,
            granted: 0,
            lease_keys: std::collections::hash_map::RandomState::new(),
            leases: HashMap::new(),
            last_scene: HashMap::new(),
            done: 0,
            reclaimed: 0,
        }
    }

    pub fn ttl(&self) -> Duration {
        self.ttl
    }

    pub fn len(&self) -> usize {
        self.states.len()
    }

    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    pub fn done_count(&self) -> usize {
        self.done
    }

    pub fn is_done(&self) -> bool {
        self.done == self.states.len()
    }

    /// Reopens leases whose time is up.
    fn expire(&mut self, now: Instant) {
        for s in &mut self.states {
            if matches!(s, State::Leased { expires, .. } if *expires <= now) {
                *s = State::Open;
                self.reclaimed += 1;
            }
        }
    }

    /// Hands `worker` an open episode (preferring its last scene), or says why there is none.
    pub fn grant(&mut self, worker: &str, now: Instant) -> Grant {
        if self.is_done() {
            return Grant::Done;
        }
        self.expire(now);
        let open = |i: &usize| self.states[*i] == State::Open;
        let preferred = self.last_scene.get(worker).and_then(|scene| {
            (0..self.states.len())
                .filter(open)
                .find(|&i| self.scenes[i] == *scene)
        });
        let Some(index) = preferred.or_else(|| (0..self.states.len()).find(open)) else {
            return Grant::Wait;
        };
        let lease = loop {
            self.granted += 1;
            let lease = self.lease_keys.hash_one(self.granted);
            if !self.leases.contains_key(&lease) {
                break lease;
            }
        };
        self.leases.insert(lease, (index, worker.to_string()));
        self.last_scene
            .insert(worker.to_string(), self.scenes[index]);
        self.states[index] = State::Leased {
            lease,
            worker: worker.to_string(),
            expires: now + self.ttl,
        };
        Grant::Granted { index, lease }
    }

    /// Extends `lease` if `worker` still holds it; false if it was lost (expired and handed on,
    /// or its episode is done).
    pub fn renew(&mut self, worker: &str, lease: u64, now: Instant) -> bool {
        self.expire(now);
        let Some(&(index, _)) = self.leases.get(&lease) else {
            return false;
        };
        match &mut self.states[index] {
            State::Leased {
                lease: l,
                worker: w,
                expires,
            } if *l == lease && w == worker => {
                *expires = now + self.ttl;
                true
            }
            _ => false,
        }
    }

    /// Reopens every episode `worker` holds (its liveliness token disappeared).
    pub fn worker_gone(&mut self, worker: &str) -> usize {
        let mut n = 0;
        for s in &mut self.states {
            if matches!(s, State::Leased { worker: w, .. } if w == worker) {
                *s = State::Open;
                n += 1;
            }
        }
        self.reclaimed += n as u64;
        self.last_scene.remove(worker);
        n
    }

    /// A result `worker` delivered under `lease`. It counts if the lease was granted to
    /// `worker` and its episode has no result yet, even when the lease had expired meanwhile (the
    /// result is as valid as the one a second worker would fly).
    pub fn accept(&mut self, lease: u64, worker: &str) -> Accept {
        let Some((index, holder)) = self.leases.get(&lease) else {
            return Accept::Unknown;
        };
        if holder != worker {
            return Accept::Forged;
        }
        let index = *index;
        if self.states[index] == State::Done {
            return Accept::Duplicate;
        }
        self.states[index] = State::Done;
        self.done += 1;
        Accept::Accepted { index }
    }

    /// The episode a lease was granted for, and the worker it was granted to.
    pub fn holder(&self, lease: u64) -> Option<(usize, &str)> {
        self.leases
            .get(&lease)
            .map(|(index, worker)| (*index, worker.as_str()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_silent_or_vanished_worker_loses_its_episode_to_another() {
        let t0 = Instant::now();
        let mut book = LeaseBook::new(vec![0, 0], Duration::from_secs(10));
        let Grant::Granted {
            index: a,
            lease: la,
        } = book.grant("w1", t0)
        else {
            panic!()
        };
        let Grant::Granted {
            index: b,
            lease: lb,
        } = book.grant("w2", t0)
        else {
            panic!()
        };
        assert_ne!(a, b);
        assert_eq!(book.grant("w3", t0), Grant::Wait);
        // w1 goes silent: after the ttl its episode is w3's.
        assert!(book.renew("w2", lb, t0 + Duration::from_secs(9)));
        let Grant::Granted { index, lease: l3 } = book.grant("w3", t0 + Duration::from_secs(11))
        else {
            panic!()
        };
        assert_eq!(index, a);
        assert!(!book.renew("w1", la, t0 + Duration::from_secs(11)), "lost");
        // w1's late result still counts once; w3's is then a duplicate.
        assert_eq!(
            book.accept(la, "w3"),
            Accept::Forged,
            "w1's lease, not w3's"
        );
        assert_eq!(book.accept(la, "w1"), Accept::Accepted { index: a });
        assert_eq!(book.accept(l3, "w3"), Accept::Duplicate);
        // w2 vanishes: its episode reopens at once.
        assert_eq!(book.worker_gone("w2"), 1);
        let Grant::Granted { index, lease } = book.grant("w3", t0 + Duration::from_secs(12)) else {
            panic!()
        };
        assert_eq!(index, b);
        assert_eq!(book.accept(lease, "w3"), Accept::Accepted { index: b });
        assert!(book.is_done());
        assert_eq!(book.grant("w3", t0), Grant::Done);
        assert_eq!(book.accept(lease ^ 1, "w3"), Accept::Unknown);
        // Lease numbers say nothing about the next one.
        assert!(![la + 1, la.wrapping_sub(1)].contains(&lb), "{la} {lb}");
    }

    #[test]
    fn workers_keep_to_their_scene() {
        let t0 = Instant::now();
        let mut book = LeaseBook::new(vec![1, 2, 1, 2], Duration::from_secs(10));
        let Grant::Granted { index: a, lease } = book.grant("w", t0) else {
            panic!()
        };
        book.accept(lease, "w");
        let Grant::Granted { index: b, .. } = book.grant("w", t0) else {
            panic!()
        };
        assert_eq!((a, b), (0, 2));
    }

    #[derive(Debug, Clone)]
    enum Op {
        Grant(u8),
        Deliver(u8),
        Renew(u8),
        Vanish(u8),
        Tick(u8),
        /// Worker `.0` hands in under a lease of worker `.1`.
        Forge(u8, u8),
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            (0..4u8).prop_map(Op::Grant),
            (0..4u8).prop_map(Op::Deliver),
            (0..4u8).prop_map(Op::Renew),
            (0..4u8).prop_map(Op::Vanish),
            (0..20u8).prop_map(Op::Tick),
            (0..4u8, 0..4u8).prop_map(|(a, b)| Op::Forge(a, b)),
        ]
    }

    proptest! {
        /// Whatever workers do, each episode is accepted exactly once, never under another
        /// worker's lease, and once every worker keeps asking and delivering, the run finishes.
        #[test]
        fn every_episode_is_accepted_exactly_once(ops in proptest::collection::vec(op(), 0..200), n in 1..8usize) {
            let t0 = Instant::now();
            let mut now = t0;
            let mut book = LeaseBook::new((0..n as u32).map(|i| i % 3).collect(), Duration::from_secs(5));
            let mut held: HashMap<u8, Vec<u64>> = HashMap::new();
            let mut accepted = vec![0u32; n];
            let deliver = |book: &mut LeaseBook, lease: u64, worker: &str, accepted: &mut Vec<u32>| {
                if let Accept::Accepted { index } = book.accept(lease, worker) {
                    accepted[index] += 1;
                }
            };
            for op in ops {
                match op {
                    Op::Grant(w) => if let Grant::Granted { lease, .. } = book.grant(&format!("w{w}"), now) {
                        held.entry(w).or_default().push(lease);
                    },
                    Op::Deliver(w) => if let Some(lease) = held.get_mut(&w).and_then(|v| v.pop()) {
                        deliver(&mut book, lease, &format!("w{w}"), &mut accepted);
                    },
                    Op::Forge(w, victim) => if let Some(&lease) = held.get(&victim).and_then(|v| v.last()) {
                        let got = book.accept(lease, &format!("w{w}"));
                        prop_assert!(w == victim || got == Accept::Forged, "{got:?}");
                        if let Accept::Accepted { index } = got {
                            accepted[index] += 1;
                            held.get_mut(&victim).map(|v| v.pop());
                        }
                    },
                    Op::Renew(w) => for lease in held.get(&w).cloned().unwrap_or_default() {
                        book.renew(&format!("w{w}"), lease, now);
                    },
                    Op::Vanish(w) => {
                        held.remove(&w);
                        book.worker_gone(&format!("w{w}"));
                    }
                    Op::Tick(s) => now += Duration::from_secs(s as u64),
                }
            }
            // One faithful worker finishes the run.
            for _ in 0..=2 * n {
                now += Duration::from_secs(6);
                match book.grant("faithful", now) {
                    Grant::Granted { lease, .. } => deliver(&mut book, lease, "faithful", &mut accepted),
                    Grant::Done => break,
                    Grant::Wait => {}
                }
            }
            prop_assert!(book.is_done());
            prop_assert!(accepted.iter().all(|&c| c == 1), "{accepted:?}");
        }
    }
}
