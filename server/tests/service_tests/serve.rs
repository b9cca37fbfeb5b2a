//! `serve` in-process on port 0 (mini-redis style): it answers, and it stops within the
//! grace period once shutdown is signalled.
use std::time::{Duration, Instant};
use viswarp_client::{Client, ServingStatus};
use viswarp_server::{serve, ServerConfig};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serves_on_port_zero_and_shuts_down_within_the_grace_period() {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (ready_tx, ready_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(serve(
        listener,
        async {
            let _ = stop_rx.await;
        },
        ServerConfig::default(),
        move || {
            let _ = ready_tx.send(());
        },
    ));
    ready_rx.await.unwrap();

    let client = Client::connect(&addr.to_string()).await.unwrap();
    assert_eq!(client.health("").await.unwrap(), ServingStatus::Serving);
    let builtins = client.list_builtins().await.unwrap();
    assert_eq!(builtins.scenes.len(), 6);

    let t0 = Instant::now();
    stop_tx.send(()).unwrap();
    let result = tokio::time::timeout(Duration::from_secs(10), server).await;
    let took = t0.elapsed();
    println!("serve returned {took:?} after the shutdown signal");
    result.expect("serve returned").unwrap().unwrap();
    assert!(took <= viswarp_server::service::SHUTDOWN_GRACE + Duration::from_secs(1));
}
