//! DDS wiring in one place: the QoS of the run's topics (the table itself, names, types and
//! depths, is [`qvec_msgs::topics`], re-exported here as [`Topic`]), and a node under the run's
//! namespace whose subscriptions all feed one inbox the node's (synchronous) main loop reads
//! with timeouts.
//!
//! Facts this follows (docs/nodes.md, "DDS"): ros2-client reads no environment, so the
//! domain comes from `--domain-id` or `ROS_DOMAIN_ID` ([`DdsSettings`]), and the discovery range from
//! [`crate::discovery`] (loopback only unless asked); topics are Reliable + KeepLast (a
//! KeepAll writer stalls on a SIGKILLed reader); the node's spinner must run (it runs on the
//! node's executor thread); dropping the node and context on exit tells peers at once.

use qvec_args::DdsSettings;
use crate::peer::{participant_of, Participant};
use crate::stop;
use crate::Incoming;
use futures::Future;
use qvec_msgs::RosMessage;
use ros2_client::{
    qos::{Durability, History, WhenFull},
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};

/// Wakes the thread that waits in [`block_on_until`].
struct ThreadWaker(std::thread::Thread);

impl std::task::Wake for ThreadWaker {
    fn wake(self: Arc<Self>) {
        self.0.unpark();
    }
    fn wake_by_ref(self: &Arc<Self>) {
        self.0.unpark();
    }
}

/// Runs `fut` on this thread until it finishes or `deadline` passes (None). The thread sleeps
/// between polls and the future's waker (RustDDS's event loop, when a sample arrives) unparks
/// it. Unlike a reactor's timer this costs no other thread a wake-up and no timer syscall per
/// wait: the node's receive path is the hot path of the lock-step exchange.
fn block_on_until<F: Future>(fut: F, deadline: Instant) -> Option<F::Output> {
    let waker = std::task::Waker::from(Arc::new(ThreadWaker(std::thread::current())));
    let mut cx = std::task::Context::from_waker(&waker);
    let mut fut = std::pin::pin!(fut);
    loop {
        if let std::task::Poll::Ready(v) = fut.as_mut().poll(&mut cx) {
            return Some(v);
        }
        let now = Instant::now();
        if now >= deadline {
            return None;
        }
        // A wake before this park makes it return at once (the thread's token), so no wake
        // is lost; a spurious return only polls again.
        std::thread::park_timeout(deadline - now);
    }
}
use std::pin::Pin;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use qvec_msgs::topics::{Topic, DEFAULT_NAMESPACE};

/// The QoS of a topic ([`qvec_msgs::topics`]), for writers and readers alike: Reliable,
/// KeepLast(depth), Volatile or (the latched robot topics) Transient Local.
pub fn qos(topic: Topic) -> QosProfile {
    let q = topic.qos();
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(100)))
        .durability(if q.latched { Durability::TransientLocal } else { Durability::Volatile })
        .history(History::KeepLast { depth: q.depth })
}

/// What to do when DDS Security refused a robot topic: keystores made before the robot topics
/// existed do not grant them.
pub fn permission_hint(topic: &str, error: &str) -> &'static str {
    let robot = Topic::of_name(topic).is_some_and(|t| t.is_robot() && t.full_name("/") == topic);
    if robot && error.contains("not allowed by security") {
        "; the keystore's permissions do not grant the robot topics (a keystore made before them): make it again with launch_scripts/keystore.sh"
    } else {
        ""
    }
}

/// Every topic of a run as (full topic name, ROS 2 type name): what a recorder subscribes to.
pub fn run_topics(namespace: &str) -> Vec<(String, String)> {
    Topic::ALL.iter().map(|t| (t.full_name(namespace), t.ros_type())).collect()
}

/// A writer on one of the run's topics: ros2-client's publisher, with what the node is doing
/// marked while a write is in DDS ([`stop::doing`]).
pub struct Pub<T: RosMessage> {
    inner: Publisher<T>,
    topic: Topic,
}

impl<T: RosMessage> Pub<T> {
    pub fn publish(&self, message: T) -> ros2_client::WriteResult<(), T> {
        let _doing = stop::doing("writing to DDS on", self.topic.base_name());
        self.inner.publish(message)
    }

    pub fn gid(&self) -> ros2_client::Gid {
        self.inner.gid()
    }
}

/// A ROS 2 node with an executor thread for its spinner (discovery); its subscriptions are read
/// on the caller's thread by [`DdsNode::recv_until`].
pub struct DdsNode {
    pub domain_id: u16,
    pub namespace: String,
    pub node_name: String,
    node: Option<Node>,
    context: Option<Context>,
    executor: Option<Arc<smol::Executor<'static>>>,
    stop_tx: Option<smol::channel::Sender<()>>,
    thread: Option<JoinHandle<()>>,
    /// Subscriptions, read on the caller's thread (no hop through another thread).
    subs: Vec<Box<dyn Inbound>>,
    ready: std::collections::VecDeque<(Incoming, Participant)>,
}

/// A subscription whose samples become [`Incoming`] messages, each with the participant of
/// the writer that sent it (all zeros for an undecodable sample).
trait Inbound: Send {
    /// One sample if one is there.
    fn try_take(&self) -> Option<(Incoming, Participant)>;
    /// The next sample, when it comes.
    fn take_async(&self) -> Pin<Box<dyn Future<Output = (Incoming, Participant)> + '_>>;
}

struct Sub<T: RosMessage> {
    sub: Subscription<T>,
    wrap: fn(T) -> Incoming,
    topic: String,
}

impl<T: RosMessage> Inbound for Sub<T> {
    fn try_take(&self) -> Option<(Incoming, Participant)> {
        match self.sub.take() {
            Ok(Some((m, info))) => Some(((self.wrap)(m), participant_of(info.publisher_gid().as_bytes()))),
            Ok(None) => None,
            Err(e) => Some((Incoming::Undecodable { topic: self.topic.clone(), error: format!("{e:?}") }, [0; 12])),
        }
    }
    fn take_async(&self) -> Pin<Box<dyn Future<Output = (Incoming, Participant)> + '_>> {
        Box::pin(async move {
            match self.sub.async_take().await {
                Ok((m, info)) => ((self.wrap)(m), participant_of(info.publisher_gid().as_bytes())),
                Err(e) => (Incoming::Undecodable { topic: self.topic.clone(), error: format!("{e:?}") }, [0; 12]),
            }
        })
    }
}

impl DdsNode {
    /// A node named `name` in `namespace`, on the domain and discovery range of `dds`. On the
    /// `unechoed` topics the node never hears its own samples (it files them itself).
    pub fn new(dds: &DdsSettings, namespace: &str, name: &str, unechoed: &[Topic]) -> anyhow::Result<Self> {
        anyhow::ensure!(namespace.starts_with('/'), "namespace {namespace:?} must start with '/'");
        let domain_id = dds.domain_id;
        let _doing = stop::doing("creating its DDS participant", "");
        let unechoed: Vec<String> = unechoed.iter().map(|t| t.dds_name(namespace)).collect();
        let context = crate::discovery::context(dds, name, &unechoed)?;
        let node_name = NodeName::new(namespace, name)
            .map_err(|e| anyhow::anyhow!("bad node name {namespace:?}/{name:?}: {e:?}"))?;
        let mut node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| anyhow::anyhow!("cannot create node {name}: {e:?}"))?;
        let spinner = node.spinner().map_err(|e| anyhow::anyhow!("cannot create spinner: {e:?}"))?;
        let executor = Arc::new(smol::Executor::new());
        let (stop_tx, stop_rx) = smol::channel::bounded::<()>(1);
        executor.spawn(async move {
            if let Err(e) = spinner.spin().await {
                tracing::warn!("spinner stopped: {e:?}");
            }
        })
        .detach();
        let ex = executor.clone();
        let thread = std::thread::Builder::new()
            .name("dds-executor".into())
            .spawn(move || {
                smol::block_on(ex.run(async move {
                    let _ = stop_rx.recv().await;
                }));
                // `ex` (the last reference once the node dropped its own) goes here, dropping
                // the spinner and every subscription before the context.
            })?;
        Ok(Self {
            domain_id,
            namespace: namespace.to_string(),
            node_name: name.to_string(),
            node: Some(node),
            context: Some(context),
            executor: Some(executor),
            stop_tx: Some(stop_tx),
            thread: Some(thread),
            subs: Vec::new(),
            ready: Default::default(),
        })
    }

    fn ros_topic<T: RosMessage>(&mut self, topic: Topic) -> anyhow::Result<ros2_client::dds::rustdds::Topic> {
        let name = Name::new(topic.namespace(&self.namespace), topic.base_name())
            .map_err(|e| anyhow::anyhow!("bad topic name {}: {e:?}", topic.base_name()))?;
        let node = self.node.as_mut().expect("node alive");
        node.create_topic(&name, MessageTypeName::new(T::PACKAGE, T::NAME), &qos(topic)).map_err(|e| {
            let full = topic.full_name(&self.namespace);
            anyhow::anyhow!("cannot create topic {full}: {e:?}{}", permission_hint(&full, &format!("{e:?}")))
        })
    }

    /// A publisher on `topic` with the topic's QoS.
    pub fn publisher<T: RosMessage>(&mut self, topic: Topic) -> anyhow::Result<Pub<T>> {
        let t = self.ros_topic::<T>(topic)?;
        let _doing = stop::doing("creating a DDS writer on", topic.base_name());
        let node = self.node.as_mut().expect("node alive");
        let inner = node
            .create_publisher::<T>(&t, Some(qos(topic)))
            .map_err(|e| anyhow::anyhow!("cannot create publisher on {}: {e:?}", topic.full_name(&self.namespace)))?;
        Ok(Pub { inner, topic })
    }

    /// Subscribe to `topic`; every sample comes out of [`DdsNode::recv_until`] through `wrap`.
    pub fn subscribe<T: RosMessage>(&mut self, topic: Topic, wrap: fn(T) -> Incoming) -> anyhow::Result<()> {
        let t = self.ros_topic::<T>(topic)?;
        let _doing = stop::doing("creating a DDS reader on", topic.base_name());
        let node = self.node.as_mut().expect("node alive");
        let sub = node
            .create_subscription::<T>(&t, Some(qos(topic)))
            .map_err(|e| anyhow::anyhow!("cannot subscribe to {}: {e:?}", topic.full_name(&self.namespace)))?;
        self.subs.push(Box::new(Sub { sub, wrap, topic: topic.full_name(&self.namespace) }));
        Ok(())
    }

    /// The next message, waiting at most until `deadline` (see [`DdsNode::recv_from_until`]).
    pub fn recv_until(&mut self, deadline: Instant) -> Option<Incoming> {
        self.recv_from_until(deadline).map(|(m, _)| m)
    }

    /// The next message and the participant of its writer, waiting at most until `deadline`.
    /// Samples already there are taken topic by topic in subscription order, each topic in its
    /// own order.
    pub fn recv_from_until(&mut self, deadline: Instant) -> Option<(Incoming, Participant)> {
        if let Some(m) = self.ready.pop_front() {
            return Some(m);
        }
        let _doing = stop::doing("taking DDS samples", "");
        for s in &self.subs {
            // Bounded: a reader that keeps failing must not hold the loop.
            for _ in 0..1024 {
                match s.try_take() {
                    Some(m @ (Incoming::Undecodable { .. }, _)) => {
                        self.ready.push_back(m);
                        break;
                    }
                    Some(m) => self.ready.push_back(m),
                    None => break,
                }
            }
        }
        if let Some(m) = self.ready.pop_front() {
            return Some(m);
        }
        let now = Instant::now();
        if deadline <= now || self.subs.is_empty() {
            if deadline > now {
                std::thread::sleep(deadline - now);
            }
            return None;
        }
        let any = futures::future::select_all(self.subs.iter().map(|s| s.take_async()));
        block_on_until(any, deadline).map(|(m, _, _)| m)
    }

    /// Number of matched subscriptions seen on a topic (discovery; best effort).
    pub fn subscription_count(&self, topic: Topic) -> usize {
        self.node.as_ref().map(|n| n.subscription_count(&topic.full_name(&self.namespace))).unwrap_or(0)
    }

    pub fn topic_name(&self, topic: Topic) -> String {
        topic.full_name(&self.namespace)
    }
}

impl Drop for DdsNode {
    /// Stop the executor (dropping the spinner and subscriptions), then the node, then the
    /// context, so that the participant says goodbye and peers notice at once.
    fn drop(&mut self) {
        let _doing = stop::doing("closing its DDS participant", "");
        // The node first, while its spinner still runs to hear the stop; then the executor
        // (spinner, subscriptions); then the context and its participant.
        self.subs.clear();
        self.node.take();
        if let Some(tx) = self.stop_tx.take() {
            let _ = tx.try_send(());
        }
        self.executor.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.context.take();
    }
}
