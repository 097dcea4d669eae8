//! The node of a process and its typed ports.

use crate::channels::{Capacity, SliceChannel, ValueChannel};
use crate::domain::Domain;
use crate::errors::{ChannelOpenError, IpcOpenError, ReceiveError, SendError};
use crate::graph::{self, Role};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue, AttributeVerifier};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::ipc;
use std::fmt;
use std::marker::PhantomData;
use std::time::Duration;

/// The dimensions of a slice payload, for example `[256, 256]` for a frame or `[64, 64, 64]`
/// for a history window. Part of a service's identity: see [`ChannelOpenError::ShapeMismatch`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    dims: [u32; 4],
    rank: usize,
}

impl Shape {
    /// At most four dimensions, each at least 1.
    pub fn new(dims: &[u32]) -> Self {
        assert!(
            !dims.is_empty() && dims.len() <= 4 && dims.iter().all(|&d| d > 0),
            "bad shape {dims:?}"
        );
        let mut d = [1; 4];
        d[..dims.len()].copy_from_slice(dims);
        Shape {
            dims: d,
            rank: dims.len(),
        }
    }

    /// A `width x height` image (stored row-major, `height` rows).
    pub fn image(width: u32, height: u32) -> Self {
        Shape::new(&[height, width])
    }

    pub fn dims(&self) -> &[u32] {
        &self.dims[..self.rank]
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.dims().iter().map(|&d| d as usize).product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let parts: Vec<String> = self.dims().iter().map(|d| d.to_string()).collect();
        f.write_str(&parts.join("x"))
    }
}

type SliceService<C> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [<C as SliceChannel>::Elem],
    <C as SliceChannel>::Header,
>;
type ValueService<C> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    <C as ValueChannel>::Msg,
    (),
>;

/// This process's iceoryx2 node: the factory for every port it uses.
pub struct Ipc {
    node: Node<ipc::Service>,
    process: String,
}

fn service_name(name: &'static str) -> Result<ServiceName, ChannelOpenError> {
    ServiceName::new(name).map_err(|e| ChannelOpenError::Other {
        service: name,
        source: e.into(),
    })
}

/// A publisher the channel refused; a full channel is named as such.
fn publisher_error(service: &'static str, max: usize, e: PublisherCreateError) -> ChannelOpenError {
    match e {
        PublisherCreateError::ExceedsMaxSupportedPublishers => {
            ChannelOpenError::PublishersFull { service, max }
        }
        e => other(service, e),
    }
}

fn other(
    service: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> ChannelOpenError {
    ChannelOpenError::Other {
        service,
        source: e.into(),
    }
}

fn classify_open_error(
    service: &'static str,
    shape: Option<Shape>,
    e: PublishSubscribeOpenOrCreateError,
) -> ChannelOpenError {
    use PublishSubscribeOpenError as E;
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(open) => match open {
            E::IncompatibleAttributes => ChannelOpenError::ShapeMismatch {
                service,
                expected: shape.map(|s| s.to_string()).unwrap_or_default(),
            },
            E::IncompatibleTypes => ChannelOpenError::TypeMismatch { service },
            E::DoesNotSupportRequestedMinBufferSize
            | E::DoesNotSupportRequestedMinHistorySize
            | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | E::DoesNotSupportRequestedAmountOfPublishers
            | E::DoesNotSupportRequestedAmountOfSubscribers
            | E::DoesNotSupportRequestedAmountOfNodes
            | E::IncompatibleOverflowBehavior => ChannelOpenError::CapacityMismatch {
                service,
                source: open.into(),
            },
            other_error => other(service, other_error),
        },
        other_error => other(service, other_error),
    }
}

impl Ipc {
    /// Refuses a port that a built-in service has not declared in the channel graph.
    fn declared(&self, channel: &'static str, role: Role) -> Result<(), ChannelOpenError> {
        if graph::permits(&self.process, channel, role) {
            Ok(())
        } else {
            Err(ChannelOpenError::Undeclared {
                service: channel,
                process: self.process.clone(),
                role: match role {
                    Role::Publish => "publish",
                    Role::Subscribe => "subscribe to",
                },
            })
        }
    }

    /// Creates the node `process` in `domain` and removes what dead nodes of the domain left
    /// behind, so a restarted process (or its replacement) starts clean.
    pub fn open(process: &str, domain: &Domain) -> Result<Self, IpcOpenError> {
        let name = NodeName::new(process)
            .map_err(|_| IpcOpenError::InvalidProcessName(process.to_string()))?;
        // Signal handling stays with the service: iceoryx2's own handlers would swallow
        // SIGTERM/SIGINT (the service runtime installs its own), and every loop checks its own shutdown flag.
        let node = NodeBuilder::new()
            .name(&name)
            .config(domain.config())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| IpcOpenError::Node {
                process: process.to_string(),
                source: e.into(),
            })?;
        node.try_cleanup_dead_nodes();
        Ok(Ipc {
            node,
            process: process.to_string(),
        })
    }

    fn slice_service<C: SliceChannel>(
        &self,
        shape: Shape,
    ) -> Result<SliceService<C>, ChannelOpenError> {
        let cap = C::CAPACITY;
        let key = AttributeKey::try_from("shape").map_err(|e| other(C::NAME, e))?;
        let value =
            AttributeValue::try_from(shape.to_string().as_str()).map_err(|e| other(C::NAME, e))?;
        let verifier = AttributeVerifier::new()
            .require(&key, &value)
            .map_err(|e| other(C::NAME, e))?;
        configure(
            self.node
                .service_builder(&service_name(C::NAME)?)
                .publish_subscribe::<[C::Elem]>()
                .user_header::<C::Header>(),
            &cap,
        )
        .open_or_create_with_attributes(&verifier)
        .map_err(|e| classify_open_error(C::NAME, Some(shape), e))
    }

    fn value_service<C: ValueChannel>(&self) -> Result<ValueService<C>, ChannelOpenError> {
        configure(
            self.node
                .service_builder(&service_name(C::NAME)?)
                .publish_subscribe::<C::Msg>(),
            &C::CAPACITY,
        )
        .open_or_create()
        .map_err(|e| classify_open_error(C::NAME, None, e))
    }

    fn wakeup_service(
        &self,
        name: &'static str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, ChannelOpenError>
    {
        let event_name = format!("{name}/ready");
        let service = ServiceName::new(&event_name).map_err(|e| other(name, e))?;
        self.node
            .service_builder(&service)
            .event()
            .max_notifiers(4)
            .max_listeners(8)
            .max_nodes(16)
            .open_or_create()
            .map_err(|e| other(name, e))
    }

    /// A publisher for a per-frame channel with payloads of `shape`; subscribers waiting on it
    /// are woken after each sample.
    pub fn publisher<C: SliceChannel>(
        &self,
        shape: Shape,
    ) -> Result<SlicePublisher<C>, ChannelOpenError> {
        self.declared(C::NAME, Role::Publish)?;
        let service = self.slice_service::<C>(shape)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(shape.len())
            .max_loaned_samples(C::CAPACITY.publisher_loans)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| publisher_error(C::NAME, C::CAPACITY.max_publishers, e))?;
        let notifier = self
            .wakeup_service(C::NAME)?
            .notifier_builder()
            .create()
            .map_err(|e| other(C::NAME, e))?;
        Ok(SlicePublisher {
            publisher,
            notifier,
            shape,
            _channel: PhantomData,
        })
    }

    /// A subscriber for a per-frame channel that queues up to the channel's buffer.
    pub fn subscriber<C: SliceChannel>(
        &self,
        shape: Shape,
    ) -> Result<SliceSubscriber<C>, ChannelOpenError> {
        self.slice_subscriber(shape, C::CAPACITY.subscriber_buffer)
    }

    fn slice_subscriber<C: SliceChannel>(
        &self,
        shape: Shape,
        buffer: usize,
    ) -> Result<SliceSubscriber<C>, ChannelOpenError> {
        self.declared(C::NAME, Role::Subscribe)?;
        let service = self.slice_service::<C>(shape)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| other(C::NAME, e))?;
        let listener = self
            .wakeup_service(C::NAME)?
            .listener_builder()
            .create()
            .map_err(|e| other(C::NAME, e))?;
        Ok(SliceSubscriber {
            subscriber,
            listener,
            shape,
            _channel: PhantomData,
        })
    }

    pub fn value_publisher<C: ValueChannel>(&self) -> Result<ValuePublisher<C>, ChannelOpenError> {
        self.declared(C::NAME, Role::Publish)?;
        let publisher = self
            .value_service::<C>()?
            .publisher_builder()
            .max_loaned_samples(C::CAPACITY.publisher_loans)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| publisher_error(C::NAME, C::CAPACITY.max_publishers, e))?;
        Ok(ValuePublisher {
            publisher,
            _channel: PhantomData,
        })
    }

    pub fn value_subscriber<C: ValueChannel>(
        &self,
    ) -> Result<ValueSubscriber<C>, ChannelOpenError> {
        self.declared(C::NAME, Role::Subscribe)?;
        let subscriber = self
            .value_service::<C>()?
            .subscriber_builder()
            .buffer_size(C::CAPACITY.subscriber_buffer)
            .create()
            .map_err(|e| other(C::NAME, e))?;
        Ok(ValueSubscriber {
            subscriber,
            _channel: PhantomData,
        })
    }
}

fn configure<
    P: fmt::Debug + ?Sized + iceoryx2::prelude::IceoryxSend,
    H: fmt::Debug + iceoryx2::prelude::ZeroCopySend,
>(
    builder: iceoryx2::service::builder::publish_subscribe::Builder<P, H, ipc::Service>,
    cap: &Capacity,
) -> iceoryx2::service::builder::publish_subscribe::Builder<P, H, ipc::Service> {
    builder
        .history_size(cap.history)
        .subscriber_max_buffer_size(cap.subscriber_buffer)
        .subscriber_max_borrowed_samples(cap.subscriber_borrowed)
        .max_publishers(cap.max_publishers)
        .max_subscribers(cap.max_subscribers)
        .max_nodes(cap.max_nodes)
        // A full buffer drops its oldest sample instead of blocking the publisher.
        .enable_safe_overflow(true)
}

/// Publishes per-frame samples written in place into shared memory.
pub struct SlicePublisher<C: SliceChannel> {
    publisher: Publisher<ipc::Service, [C::Elem], C::Header>,
    notifier: Notifier<ipc::Service>,
    shape: Shape,
    _channel: PhantomData<C>,
}

impl<C: SliceChannel> SlicePublisher<C> {
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// Loans a zeroed sample, lets `fill` write the header and the payload in place, sends it
    /// and wakes waiting subscribers. Returns the number of subscribers reached.
    pub fn publish(
        &self,
        fill: impl FnOnce(&mut C::Header, &mut [C::Elem]),
    ) -> Result<usize, SendError> {
        let mut sample =
            self.publisher
                .loan_slice(self.shape.len())
                .map_err(|e| SendError::Loan {
                    service: C::NAME,
                    source: e.into(),
                })?;
        let mut header = C::Header::default();
        fill(&mut header, sample.payload_mut());
        *sample.user_header_mut() = header;
        let reached = sample.send().map_err(|e| SendError::Send {
            service: C::NAME,
            source: e.into(),
        })?;
        // A failed wake-up only delays a subscriber until its next timeout; the sample is out.
        let _ = self.notifier.notify();
        Ok(reached)
    }
}

/// A received per-frame sample, still in shared memory.
pub struct Received<C: SliceChannel> {
    sample: Sample<ipc::Service, [C::Elem], C::Header>,
}

impl<C: SliceChannel> Received<C> {
    pub fn header(&self) -> &C::Header {
        self.sample.user_header()
    }

    pub fn payload(&self) -> &[C::Elem] {
        self.sample.payload()
    }
}

/// Receives per-frame samples.
pub struct SliceSubscriber<C: SliceChannel> {
    subscriber: Subscriber<ipc::Service, [C::Elem], C::Header>,
    listener: Listener<ipc::Service>,
    shape: Shape,
    _channel: PhantomData<C>,
}

impl<C: SliceChannel> SliceSubscriber<C> {
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// The oldest queued sample, if any; never blocks.
    pub fn receive(&self) -> Result<Option<Received<C>>, ReceiveError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| ReceiveError::Receive {
                service: C::NAME,
                source: e.into(),
            })?;
        match sample {
            None => Ok(None),
            Some(sample) if sample.payload().len() != self.shape.len() => {
                Err(ReceiveError::LengthMismatch {
                    service: C::NAME,
                    expected: self.shape.len(),
                    found: sample.payload().len(),
                })
            }
            Some(sample) => Ok(Some(Received { sample })),
        }
    }

    /// The newest queued sample, dropping older ones; never blocks.
    pub fn receive_latest(&self) -> Result<Option<Received<C>>, ReceiveError> {
        let mut newest = None;
        while let Some(sample) = self.receive()? {
            newest = Some(sample);
        }
        Ok(newest)
    }

    /// Sleeps until a publisher announces a sample or `timeout` passes. Returns whether a
    /// wake-up arrived; samples may also be there without one (check [`Self::receive`] first).
    pub fn wait(&self, timeout: Duration) -> bool {
        self.listener
            .timed_wait(|_| {}, timeout)
            .map(|n| n > 0)
            .unwrap_or(false)
    }
}

/// Publishes small values by copy.
pub struct ValuePublisher<C: ValueChannel> {
    publisher: Publisher<ipc::Service, C::Msg, ()>,
    _channel: PhantomData<C>,
}

impl<C: ValueChannel> ValuePublisher<C> {
    pub fn send(&self, msg: C::Msg) -> Result<usize, SendError> {
        self.publisher.send_copy(msg).map_err(|e| SendError::Send {
            service: C::NAME,
            source: e.into(),
        })
    }
}

/// Receives small values by copy.
pub struct ValueSubscriber<C: ValueChannel> {
    subscriber: Subscriber<ipc::Service, C::Msg, ()>,
    _channel: PhantomData<C>,
}

impl<C: ValueChannel> ValueSubscriber<C> {
    /// The oldest queued value, if any; never blocks.
    pub fn receive(&self) -> Result<Option<C::Msg>, ReceiveError> {
        self.subscriber
            .receive()
            .map(|s| s.map(|s| *s.payload()))
            .map_err(|e| ReceiveError::Receive {
                service: C::NAME,
                source: e.into(),
            })
    }

    /// The newest queued value, dropping older ones; never blocks.
    pub fn receive_latest(&self) -> Result<Option<C::Msg>, ReceiveError> {
        let mut newest = None;
        while let Some(v) = self.receive()? {
            newest = Some(v);
        }
        Ok(newest)
    }
}
