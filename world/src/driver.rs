//! The one parallel driver: flies many episodes on all cores, one [`Env`] per worker.

use openvln_schemas::EpisodeSpec;
use rayon::prelude::*;

use crate::config::SimConfig;
use crate::env::{Env, SimError};

/// Calls `fly(env, state, i)` for every `i` in `0..episodes.len()` in parallel and returns the
/// results in input order, or the first error.
///
/// Episodes are taken in (scene, index) order, so a worker mostly flies one scene after another
/// and rarely regenerates its city; `min_len` is the fewest episodes a worker takes at a time
/// (more keeps a worker on its scene longer, fewer balances the load better). Each worker
/// builds its own [`Env`] from `config` and its own `state` with `worker` (e.g. a policy), and
/// reuses both for all its episodes. An environment that cannot be built from `config` is the
/// error.
pub fn by_scene<W, R, E>(
    config: &SimConfig,
    episodes: &[EpisodeSpec],
    min_len: usize,
    worker: impl Fn() -> W + Sync + Send,
    fly: impl Fn(&mut Env, &mut W, usize) -> Result<R, E> + Sync + Send,
) -> Result<Vec<R>, E>
where
    R: Send,
    E: From<SimError> + Send,
{
    let mut order: Vec<usize> = (0..episodes.len()).collect();
    order.sort_by_key(|&i| (episodes[i].scene, i));
    let mut done: Vec<(usize, R)> = order
        .par_iter()
        .with_min_len(min_len)
        .map_init(
            || (Env::new(config.clone()), worker()),
            |(env, state), &i| {
                let env = env.as_mut().map_err(|e| E::from(e.clone()))?;
                Ok((i, fly(env, state, i)?))
            },
        )
        .collect::<Result<_, E>>()?;
    done.sort_by_key(|(i, _)| *i);
    Ok(done.into_iter().map(|(_, r)| r).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::tests::spec;

    #[test]
    fn results_come_back_in_input_order_and_workers_keep_their_state() {
        let episodes: Vec<EpisodeSpec> = [3, 1, 3, 0, 1, 2, 0]
            .iter()
            .enumerate()
            .map(|(k, &scene)| EpisodeSpec {
                id: format!("e{k}"),
                scene,
                ..spec([100.0, 100.0, 10.0], 0.0)
            })
            .collect();
        let out = by_scene(
            &SimConfig::default(),
            &episodes,
            2,
            || 0usize,
            |_, flown, i| {
                *flown += 1;
                Ok::<_, SimError>((episodes[i].id.clone(), *flown))
            },
        )
        .unwrap();
        let ids: Vec<_> = out.iter().map(|(id, _)| id.clone()).collect();
        let expect: Vec<_> = episodes.iter().map(|e| e.id.clone()).collect();
        assert_eq!(ids, expect);
        assert!(
            out.iter().any(|(_, n)| *n > 1),
            "a worker flies several episodes"
        );

        let mut bad = SimConfig::default();
        bad.airframe.physics_dt = 1e-7;
        let e = by_scene(&bad, &episodes, 1, || (), |_, _, _| Ok::<_, SimError>(()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("airframe.physics_dt"), "{e}");
    }
}
