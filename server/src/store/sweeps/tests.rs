use super::*;
use crate::store::jobs::{Finish, Lease};

on_both_backends!(
    a_sweep_ends_with_its_last_child,
    cancel_of_the_sweep_reaches_every_child,
    a_sweep_whose_children_all_failed_fails,
);

fn children(n: usize) -> Vec<NewChild> {
    (0..n)
        .map(|k| NewChild {
            kind: "spin".into(),
            spec_json: format!(r#"{{"seed":{k}}}"#),
            datasets: vec![],
        })
        .collect()
}

async fn sweep(s: &Store, n: usize) -> (String, Vec<String>) {
    let parent = s
        .insert_sweep("{}", &[], &children(n), 3)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(
        (parent.kind.as_str(), parent.state),
        ("sweep", JobState::Running)
    );
    let kids: Vec<String> = s
        .jobs_where(None, None, Some(&parent.id))
        .await
        .unwrap()
        .into_iter()
        .map(|j| {
            assert_eq!(
                (j.state, j.parent.as_deref()),
                (JobState::Queued, Some(parent.id.as_str()))
            );
            j.id
        })
        .collect();
    assert_eq!(kids.len(), n);
    (parent.id, kids)
}

async fn state(s: &Store, id: &str) -> JobState {
    s.job(id).await.unwrap().unwrap().state
}

/// Children are claimed like any job, the parent never (even when its kind is asked for);
/// the parent's progress counts ended children, and it ends in the transaction of the last
/// child: succeeded when one child succeeded, a failed and a cancelled child beside it.
async fn a_sweep_ends_with_its_last_child(s: &Store, _: &std::path::Path) {
    let (parent, kids) = sweep(s, 3).await;
    let kinds = ["spin", SWEEP_KIND];
    let a = s.claim("w1", 60_000, &kinds, true).await.unwrap().unwrap();
    let b = s.claim("w1", 60_000, &kinds, false).await.unwrap().unwrap();
    assert_eq!(
        (a.id.as_str(), b.id.as_str()),
        (kids[0].as_str(), kids[1].as_str())
    );
    assert_eq!(s.request_cancel(&kids[2]).await.unwrap(), JobState::Queued);
    assert!(
        s.claim("w2", 60_000, &kinds, true).await.unwrap().is_none(),
        "the parent is never claimed"
    );
    let done = Finish::Succeeded {
        result_json: "{}".into(),
    };
    assert!(s.finish(&a.id, &a.token, done).await.unwrap());
    let p = s.job(&parent).await.unwrap().unwrap();
    assert_eq!(p.state, JobState::Running);
    assert_eq!(p.progress["metrics"]["succeeded"], 1);
    assert_eq!(p.progress["metrics"]["cancelled"], 1);
    assert!((p.progress["fraction"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-12);
    let failed = Finish::Failed {
        error: "boom".into(),
        result_json: None,
    };
    assert!(s.finish(&b.id, &b.token, failed).await.unwrap());
    let p = s.job(&parent).await.unwrap().unwrap();
    assert_eq!((p.state, p.error.as_deref()), (JobState::Succeeded, None));
    assert_eq!(p.progress["fraction"], 1.0);
    assert!(p.finished_at.is_some());
    let events = s.events_after(&parent, 0).await.unwrap();
    let kinds: Vec<&str> = events.iter().map(|e| e.event.as_str()).collect();
    assert_eq!(kinds, ["progress", "progress", "progress", "state"]);
    assert!(events[3].data.contains("succeeded"));
    assert!(matches!(
        s.request_cancel(&parent).await,
        Err(CancelError::Ended(_, "succeeded"))
    ));
    // Jobs outside the sweep are not its children.
    s.insert_job("spin", "{}", &[], 3).await.unwrap().unwrap();
    assert_eq!(
        s.jobs_where(None, None, Some(&parent)).await.unwrap().len(),
        3
    );
    assert_eq!(
        s.jobs_where(None, Some(SWEEP_KIND), None)
            .await
            .unwrap()
            .len(),
        1
    );
}

/// Cancel of the parent ends its queued children at once and flags its running one (its
/// heartbeat says so); the parent ends cancelled once that child stopped.
async fn cancel_of_the_sweep_reaches_every_child(s: &Store, _: &std::path::Path) {
    let (parent, kids) = sweep(s, 3).await;
    let a = s
        .claim("w1", 60_000, &["spin"], true)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(s.request_cancel(&parent).await.unwrap(), JobState::Running);
    assert_eq!(state(s, &kids[1]).await, JobState::Cancelled);
    assert_eq!(state(s, &kids[2]).await, JobState::Cancelled);
    assert_eq!(
        state(s, &parent).await,
        JobState::Running,
        "until its running child stopped"
    );
    assert_eq!(
        s.heartbeat(&a.id, &a.token, 60_000).await.unwrap(),
        Lease::Held {
            cancel_requested: true
        }
    );
    assert!(
        s.claim("w2", 60_000, &["spin"], true)
            .await
            .unwrap()
            .is_none()
    );
    assert!(s.finish(&a.id, &a.token, Finish::Cancelled).await.unwrap());
    assert_eq!(state(s, &parent).await, JobState::Cancelled);
    assert_eq!(state(s, &kids[0]).await, JobState::Cancelled);
    // A sweep whose children were all queued ends at once.
    let (parent, _) = sweep(s, 2).await;
    s.request_cancel(&parent).await.unwrap();
    assert_eq!(state(s, &parent).await, JobState::Cancelled);
}

/// No child succeeded: the parent fails and says why; a child that crashed its worker up
/// to the cap counts as failed (the claim that gives up on it settles the parent).
async fn a_sweep_whose_children_all_failed_fails(s: &Store, _: &std::path::Path) {
    let parent = s
        .insert_sweep("{}", &[], &children(2), 1)
        .await
        .unwrap()
        .unwrap()
        .id;
    let a = s
        .claim("w1", 60_000, &["spin"], true)
        .await
        .unwrap()
        .unwrap();
    assert!(
        s.finish(
            &a.id,
            &a.token,
            Finish::Failed {
                error: "x".into(),
                result_json: None
            }
        )
        .await
        .unwrap()
    );
    let b = s
        .claim("w1", 60_000, &["spin"], true)
        .await
        .unwrap()
        .unwrap();
    let sql = "UPDATE jobs SET lease_until = 0 WHERE state = 'running'";
    match &s.db {
        Db::Sqlite(pool) => sqlx::query(sql).execute(pool).await.map(drop),
        Db::Postgres(pool) => sqlx::query(sql).execute(pool).await.map(drop),
    }
    .unwrap();
    assert!(
        s.claim("w2", 60_000, &["spin"], true)
            .await
            .unwrap()
            .is_none()
    );
    assert_eq!(state(s, &b.id).await, JobState::Failed);
    let p = s.job(&parent).await.unwrap().unwrap();
    assert_eq!(p.state, JobState::Failed);
    assert_eq!(
        p.error.as_deref(),
        Some("none of the 2 children succeeded (2 failed, 0 cancelled)")
    );
}
