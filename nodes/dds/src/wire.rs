//! Raw CDR over DDS: readers that hand over each sample's bytes exactly as they arrived (the
//! encapsulation header and the payload, undecoded), and writers that send recorded bytes
//! unchanged. The recorder and `replay republish` use these, so a bag holds the wire bytes and
//! a replay puts the same bytes back on the wire.
//!
//! These are plain RustDDS readers and writers on a ros2-client [`Context`] with the topic names
//! (`rt/<ns>/<topic>`), type names (`pkg::msg::dds_::Type_`) and QoS of [`crate::dds::Topic`].

use qvec_bag::now_ns;
use ros2_client::dds::rustdds::{
    self, bytes::Bytes, no_key, QosPolicies, RepresentationIdentifier, Timestamp,
};
use crate::discovery::DdsSettings;
use ros2_client::{Context, MessageTypeName, QosProfile};
use std::sync::mpsc;
use std::sync::Arc;
use std::thread::JoinHandle;

/// A sample's bytes: 4-byte encapsulation header, then the payload.
#[derive(Clone, Debug, PartialEq)]
pub struct RawCdr(pub Vec<u8>);

/// Adapter that decodes nothing: it keeps the bytes (and rebuilds the encapsulation header
/// RustDDS strips off: representation id, options 00 00).
pub struct RawAdapter;

#[derive(Clone, Copy)]
pub struct RawDecoder;

impl no_key::DeserializerAdapter<RawCdr> for RawAdapter {
    type Error = std::io::Error;
    type Decoded = RawCdr;
    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[RepresentationIdentifier::CDR_LE, RepresentationIdentifier::CDR_BE]
    }
    fn transform_decoded(decoded: RawCdr) -> RawCdr {
        decoded
    }
}

impl<'de> no_key::Decode<'de, RawCdr> for RawDecoder {
    type Error = std::io::Error;
    fn decode_bytes(self, input: &'de [u8], encoding: RepresentationIdentifier) -> Result<RawCdr, std::io::Error> {
        let mut v = Vec::with_capacity(4 + input.len());
        v.extend_from_slice(&encoding.to_bytes());
        v.extend_from_slice(&[0, 0]);
        v.extend_from_slice(input);
        Ok(RawCdr(v))
    }
}

impl no_key::DefaultDecoder<RawCdr> for RawAdapter {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

impl no_key::SerializerAdapter<RawCdr> for RawAdapter {
    type Error = std::io::Error;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }
    fn to_bytes(value: &RawCdr) -> Result<Bytes, std::io::Error> {
        if value.0.len() < 4 || value.0[..2] != [0x00, 0x01] {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "only little-endian CDR (header 00 01) can be republished",
            ));
        }
        Ok(Bytes::copy_from_slice(&value.0[4..]))
    }
}

/// RTPS time to ns since the Unix epoch.
pub fn timestamp_ns(t: Timestamp) -> u64 {
    let ticks = t.to_ticks();
    (ticks >> 32) * 1_000_000_000 + (((ticks & 0xffff_ffff) * 1_000_000_000) >> 32)
}

/// ns since the Unix epoch to RTPS time.
pub fn ns_timestamp(ns: u64) -> Timestamp {
    let secs = ns / 1_000_000_000;
    let frac = ((ns % 1_000_000_000) << 32) / 1_000_000_000;
    Timestamp::from_ticks((secs << 32) | frac)
}

/// "pkg/msg/Type" to the ros2-client type name.
pub fn message_type_name(ros_type: &str) -> anyhow::Result<MessageTypeName> {
    match ros_type.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] | [pkg, ty] => Ok(MessageTypeName::new(pkg, ty)),
        _ => anyhow::bail!("type name {ros_type:?} is not pkg/msg/Type"),
    }
}

/// One topic to read or write: full ROS 2 name, "pkg/msg/Type", QoS.
#[derive(Clone, Debug)]
pub struct TopicSpec {
    pub name: String,
    pub ros_type: String,
    pub qos: QosProfile,
    pub depth: usize,
    /// Transient Local (what the bag's QoS record says).
    pub latched: bool,
}

impl TopicSpec {
    /// The run topics of [`crate::dds::Topic`] under `namespace`.
    pub fn run_topics(namespace: &str) -> Vec<TopicSpec> {
        crate::dds::Topic::ALL
            .iter()
            .map(|t| TopicSpec::of(*t, t.full_name(namespace)))
            .collect()
    }

    /// Topic `t` of the table under the name `name`.
    pub fn of(t: crate::dds::Topic, name: String) -> TopicSpec {
        TopicSpec { name, ros_type: t.ros_type(), qos: crate::dds::qos(t), depth: t.depth(), latched: t.qos().latched }
    }

    /// The QoS the bag records for this topic.
    pub fn record_qos(&self) -> qvec_bag::Qos {
        qvec_bag::Qos { depth: self.depth, latched: self.latched }
    }

    /// A topic outside the run table: Reliable, KeepLast(depth), Volatile like the run's.
    pub fn other(name: &str, ros_type: &str, depth: usize) -> TopicSpec {
        use ros2_client::qos::{Durability, History, WhenFull};
        let qos = QosProfile::publisher_default()
            .reliability_reliable(WhenFull::Wait(std::time::Duration::from_millis(100)))
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth });
        TopicSpec { name: name.to_string(), ros_type: ros_type.to_string(), qos, depth, latched: false }
    }
}

/// A received sample.
#[derive(Clone, Debug)]
pub struct RawSample {
    /// Index into the topic list given to [`RawReaders::new`].
    pub topic: usize,
    pub data: Vec<u8>,
    /// Receive time (ns since the Unix epoch).
    pub log_time: u64,
    /// The writer's source timestamp (receive time if it sent none).
    pub publish_time: u64,
}

fn dds_topic(ctx: &Context, t: &TopicSpec) -> anyhow::Result<rustdds::Topic> {
    anyhow::ensure!(t.name.starts_with('/'), "topic {:?} must be absolute", t.name);
    ctx.create_topic(qvec_msgs::topics::dds_topic_name(&t.name), message_type_name(&t.ros_type)?, &t.qos)
        .map_err(|e| anyhow::anyhow!("cannot create topic {}: {e:?}{}", t.name, crate::dds::permission_hint(&t.name, &format!("{e:?}"))))
}

/// Raw readers on a set of topics; samples arrive on one channel in arrival order.
pub struct RawReaders {
    pub topics: Vec<TopicSpec>,
    pub rx: mpsc::Receiver<RawSample>,
    executor: Option<Arc<smol::Executor<'static>>>,
    stop_tx: Option<smol::channel::Sender<()>>,
    thread: Option<JoinHandle<()>>,
    context: Option<Context>,
}

impl RawReaders {
    pub fn new(dds: &DdsSettings, topics: Vec<TopicSpec>) -> anyhow::Result<Self> {
        let context = crate::discovery::context(dds, qvec_msgs::Role::Recorder.wire(), &[])?;
        let subscriber = context
            .domain_participant()
            .create_subscriber(&QosPolicies::from(&topics.first().map(|t| t.qos.clone()).unwrap_or_else(QosProfile::publisher_default)))
            .map_err(|e| anyhow::anyhow!("cannot create DDS subscriber: {e:?}"))?;
        let executor = Arc::new(smol::Executor::new());
        let (tx, rx) = mpsc::channel();
        for (i, t) in topics.iter().enumerate() {
            let topic = dds_topic(&context, t)?;
            let reader = subscriber
                .create_simple_datareader_no_key::<RawCdr, RawAdapter>(&topic, Some(QosPolicies::from(&t.qos)))
                .map_err(|e| anyhow::anyhow!("cannot subscribe to {}: {e:?}", t.name))?;
            let tx = tx.clone();
            let name = t.name.clone();
            executor
                .spawn(async move {
                    use futures::StreamExt;
                    let stream = reader.as_async_stream();
                    futures::pin_mut!(stream);
                    while let Some(item) = stream.next().await {
                        match item {
                            Ok(dcc) => {
                                let log_time = timestamp_ns(dcc.receive_instant);
                                let publish_time = dcc.write_options.source_timestamp().map(timestamp_ns).unwrap_or(log_time);
                                let s = RawSample { topic: i, data: dcc.sample.0, log_time, publish_time };
                                if tx.send(s).is_err() {
                                    break;
                                }
                            }
                            Err(e) => tracing::warn!("{name}: read error: {e:?}"),
                        }
                    }
                })
                .detach();
        }
        let (stop_tx, stop_rx) = smol::channel::bounded::<()>(1);
        let ex = executor.clone();
        let thread = std::thread::Builder::new().name("raw-readers".into()).spawn(move || {
            smol::block_on(ex.run(async move {
                let _ = stop_rx.recv().await;
            }));
        })?;
        Ok(Self { topics, rx, executor: Some(executor), stop_tx: Some(stop_tx), thread: Some(thread), context: Some(context) })
    }
}

impl RawReaders {
    /// A raw writer on `t` in these readers' participant (the recorder announces its status
    /// with it, so that a sim can wait until the recorder is there).
    pub fn writer(&self, t: &TopicSpec) -> anyhow::Result<RawWriter> {
        let context = self.context.as_ref().expect("alive");
        let publisher = context
            .domain_participant()
            .create_publisher(&QosPolicies::from(&t.qos))
            .map_err(|e| anyhow::anyhow!("cannot create DDS publisher: {e:?}"))?;
        let topic = dds_topic(context, t)?;
        let writer = publisher
            .create_datawriter_no_key::<RawCdr, RawAdapter>(&topic, Some(QosPolicies::from(&t.qos)))
            .map_err(|e| anyhow::anyhow!("cannot publish on {}: {e:?}", t.name))?;
        Ok(RawWriter { name: t.name.clone(), writer, _publisher: publisher })
    }
}

/// One raw writer (see [`RawReaders::writer`]).
pub struct RawWriter {
    name: String,
    writer: no_key::DataWriter<RawCdr, RawAdapter>,
    _publisher: rustdds::Publisher,
}

impl RawWriter {
    /// Publish CDR bytes (with their encapsulation header), stamped now.
    pub fn write(&self, data: Vec<u8>) -> anyhow::Result<()> {
        self.writer.write(RawCdr(data), Some(ns_timestamp(now_ns()))).map_err(|e| anyhow::anyhow!("publish on {}: {e:?}", self.name))
    }
}

impl Drop for RawReaders {
    /// Readers (in the executor's tasks) first, then the context: peers see us leave at once.
    fn drop(&mut self) {
        if let Some(tx) = self.stop_tx.take() {
            let _ = tx.try_send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.executor.take();
        self.context.take();
    }
}

/// Raw writers, one per topic.
pub struct RawWriters {
    pub topics: Vec<TopicSpec>,
    writers: Vec<no_key::DataWriter<RawCdr, RawAdapter>>,
    _publisher: rustdds::Publisher,
    context: Option<Context>,
}

impl RawWriters {
    pub fn new(dds: &DdsSettings, topics: Vec<TopicSpec>) -> anyhow::Result<Self> {
        let context = crate::discovery::context(dds, qvec_msgs::Role::Replay.wire(), &[])?;
        let publisher = context
            .domain_participant()
            .create_publisher(&QosPolicies::from(&topics.first().map(|t| t.qos.clone()).unwrap_or_else(QosProfile::publisher_default)))
            .map_err(|e| anyhow::anyhow!("cannot create DDS publisher: {e:?}"))?;
        let mut writers = Vec::new();
        for t in &topics {
            let topic = dds_topic(&context, t)?;
            writers.push(
                publisher
                    .create_datawriter_no_key::<RawCdr, RawAdapter>(&topic, Some(QosPolicies::from(&t.qos)))
                    .map_err(|e| anyhow::anyhow!("cannot publish on {}: {e:?}", t.name))?,
            );
        }
        Ok(Self { topics, writers, _publisher: publisher, context: Some(context) })
    }

    /// Readers of topic `i` this participant has discovered (other participants' readers of its
    /// DDS name: those its writer serves).
    pub fn matched(&self, i: usize) -> usize {
        let Some(ctx) = &self.context else { return 0 };
        let dp = ctx.domain_participant();
        let (own, name) = (rustdds::RTPSEntity::guid(&dp).prefix, qvec_msgs::topics::dds_topic_name(&self.topics[i].name));
        dp.discovered_readers()
            .iter()
            .filter(|r| r.subscription_topic_data.topic_name == name && r.reader_proxy.remote_reader_guid.prefix != own)
            .count()
    }

    /// Reliable readers of topic `i` that have answered its writer (so have matched it too: a
    /// reader this writer has matched but that has not matched the writer drops what it sends).
    pub fn answered(&self, i: usize) -> usize {
        self.writers[i].wait_for_answering_readers(usize::MAX, std::time::Duration::ZERO)
    }

    /// Whether every reliable reader of topic `i` acknowledged all it was sent within `max_wait`.
    pub fn acknowledged(&self, i: usize, max_wait: std::time::Duration) -> bool {
        self.writers[i].wait_for_acknowledgments(max_wait).unwrap_or(false)
    }

    /// Publish recorded bytes on topic `i`, stamped with `publish_time_ns` (0: now).
    pub fn write(&self, i: usize, data: &[u8], publish_time_ns: u64) -> anyhow::Result<()> {
        let ts = if publish_time_ns == 0 { ns_timestamp(now_ns()) } else { ns_timestamp(publish_time_ns) };
        self.writers[i]
            .write(RawCdr(data.to_vec()), Some(ts))
            .map_err(|e| anyhow::anyhow!("publish on {}: {e:?}", self.topics[i].name))
    }
}

impl Drop for RawWriters {
    fn drop(&mut self) {
        self.writers.clear();
        self.context.take();
    }
}
