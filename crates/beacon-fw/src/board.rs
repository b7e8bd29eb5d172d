//! The RP2040 (Raspberry Pi Pico) board: pins, timer, flash store and USB, around the
//! portable logic.
//!
//! Pin map: GP0..GP15 drive LED group `g = 4*r + c` (high = lit, through two ULN2803A),
//! GP16 is the brightness PWM (20 kHz, active high, to a high-side P-MOSFET on the LED
//! supply). USB: one CDC-ACM serial interface and one vendor-defined HID interface (64-byte
//! reports) carry the configuration protocol. The configuration record lives in the last 4 KiB
//! flash sector, which `memory.x` keeps out of the image.
//!
//! Tasks: the LED loop sleeps on the hardware alarm until `Beacon::next_change_after` (or a
//! configuration change) and then writes `Beacon::mask_at(now)`; the USB, CDC and HID tasks
//! feed received bytes to their own `Session` and write replies without ever blocking the LED
//! loop.

use core::cell::RefCell;

use beacon_fw::config::RECORD_LEN;
use beacon_fw::led::{LedDriver, PinDriver, PwmDimmer};
use beacon_fw::{Beacon, ConfigStore, Error, Session};
use beacon_proto::{HID_REPORT, USB_PID, USB_VID};
use embassy_executor::Spawner;
use embassy_rp::bind_interrupts;
use embassy_rp::flash::{Blocking, Flash, ERASE_SIZE};
use embassy_rp::gpio::{Level, Output};
use embassy_rp::peripherals::{FLASH, USB};
use embassy_rp::pwm::{Config as PwmConfig, Pwm};
use embassy_rp::usb::{Driver, InterruptHandler};
use embassy_sync::blocking_mutex::raw::CriticalSectionRawMutex;
use embassy_sync::blocking_mutex::Mutex;
use embassy_sync::signal::Signal;
use embassy_time::{Instant, Timer};
use embassy_usb::class::cdc_acm::{CdcAcmClass, State as CdcState};
use embassy_usb::class::hid::{Config as HidConfig, HidReaderWriter, State as HidState};
use embassy_usb::{Builder, Config as UsbConfig, UsbDevice};
use panic_halt as _;
use static_cell::StaticCell;

bind_interrupts!(struct Irqs {
    USBCTRL_IRQ => InterruptHandler<USB>;
});

const FLASH_SIZE: usize = 2 * 1024 * 1024;
const STORE_OFFSET: u32 = (FLASH_SIZE - ERASE_SIZE) as u32;
/// 125 MHz / 6250 = 20 kHz.
const PWM_TOP: u16 = 6249;

/// Vendor-defined HID: one 64-byte input and one 64-byte output report, no report ids.
static HID_DESCRIPTOR: [u8; 34] = [
    0x06, 0x00, 0xFF, // Usage Page (vendor 0xFF00)
    0x09, 0x01, // Usage (1)
    0xA1, 0x01, // Collection (Application)
    0x09, 0x02, //   Usage (2)
    0x15, 0x00, //   Logical Minimum (0)
    0x26, 0xFF, 0x00, //   Logical Maximum (255)
    0x75, 0x08, //   Report Size (8)
    0x95, 0x40, //   Report Count (64)
    0x81, 0x02, //   Input (Data, Var, Abs)
    0x09, 0x03, //   Usage (3)
    0x15, 0x00, //   Logical Minimum (0)
    0x26, 0xFF, 0x00, //   Logical Maximum (255)
    0x75, 0x08, //   Report Size (8)
    0x95, 0x40, //   Report Count (64)
    0x91, 0x02, //   Output (Data, Var, Abs)
    0xC0, // End Collection
];

type UsbDriver = Driver<'static, USB>;

/// The last flash sector as the configuration store.
struct FlashStore {
    flash: Flash<'static, FLASH, Blocking, FLASH_SIZE>,
}

impl ConfigStore for FlashStore {
    fn load(&mut self, buf: &mut [u8; RECORD_LEN]) -> Result<(), Error> {
        self.flash
            .blocking_read(STORE_OFFSET, buf)
            .map_err(|_| Error::Store)
    }

    fn save(&mut self, record: &[u8; RECORD_LEN]) -> Result<(), Error> {
        // Erasing stops XIP for ~50 ms with interrupts off: the pattern freezes meanwhile.
        self.flash
            .blocking_erase(STORE_OFFSET, STORE_OFFSET + ERASE_SIZE as u32)
            .map_err(|_| Error::Store)?;
        self.flash
            .blocking_write(STORE_OFFSET, record)
            .map_err(|_| Error::Store)
    }
}

struct Shared {
    beacon: Beacon,
    store: FlashStore,
}

static SHARED: Mutex<CriticalSectionRawMutex, RefCell<Option<Shared>>> =
    Mutex::new(RefCell::new(None));
/// Raised after every handled request, so the LED loop recomputes its next wake-up.
static CHANGED: Signal<CriticalSectionRawMutex, ()> = Signal::new();

fn now_us() -> u64 {
    Instant::now().as_micros()
}

/// Feeds bytes to `session`, collecting replies in `out`; returns (reply length, reset asked).
fn handle(session: &mut Session, bytes: &[u8], out: &mut [u8]) -> (usize, bool) {
    let mut len = 0;
    let reset = SHARED.lock(|cell| {
        let mut guard = cell.borrow_mut();
        let Some(shared) = guard.as_mut() else {
            return false;
        };
        let Shared { beacon, store } = shared;
        session.feed(bytes, beacon, store, now_us(), |reply| {
            // A reply that does not fit is dropped; the host times out and retries.
            if let Some(dst) = out.get_mut(len..len + reply.len()) {
                dst.copy_from_slice(reply);
                len += reply.len();
            }
        })
    });
    CHANGED.signal(());
    (len, reset)
}

async fn reset_after_reply() -> ! {
    // Let the host collect the reply before the USB device disappears.
    Timer::after_millis(50).await;
    cortex_m::peripheral::SCB::sys_reset()
}

#[embassy_executor::task]
async fn usb_task(mut usb: UsbDevice<'static, UsbDriver>) -> ! {
    usb.run().await
}

#[embassy_executor::task]
async fn cdc_task(mut class: CdcAcmClass<'static, UsbDriver>) -> ! {
    let mut rx = [0u8; 64];
    let mut tx = [0u8; 640];
    loop {
        class.wait_connection().await;
        // A new connection starts with nothing buffered from the last one.
        let mut session = Session::new();
        while let Ok(n) = class.read_packet(&mut rx).await {
            let (len, reset) = handle(&mut session, &rx[..n], &mut tx);
            for chunk in tx[..len].chunks(64) {
                if class.write_packet(chunk).await.is_err() {
                    break;
                }
            }
            // A transfer that ends on a full packet needs a zero-length packet to end it.
            if len > 0 && len % 64 == 0 {
                let _ = class.write_packet(&[]).await;
            }
            if reset {
                reset_after_reply().await;
            }
        }
    }
}

#[embassy_executor::task]
async fn hid_task(hid: HidReaderWriter<'static, UsbDriver, HID_REPORT, HID_REPORT>) -> ! {
    let (mut reader, mut writer) = hid.split();
    let mut session = Session::new();
    let mut rx = [0u8; HID_REPORT];
    let mut tx = [0u8; 640];
    loop {
        let Ok(n) = reader.read(&mut rx).await else {
            session = Session::new();
            Timer::after_millis(10).await;
            continue;
        };
        let (len, reset) = handle(&mut session, &rx[..n], &mut tx);
        for chunk in tx[..len].chunks(HID_REPORT) {
            let Ok(report) = beacon_proto::hid_report(chunk) else {
                break;
            };
            if writer.write(&report).await.is_err() {
                break;
            }
        }
        if reset {
            reset_after_reply().await;
        }
    }
}

#[embassy_executor::main(
    executor = "embassy_rp::executor::Executor",
    entry = "cortex_m_rt::entry"
)]
async fn main(spawner: Spawner) {
    let p = embassy_rp::init(Default::default());

    let mut store = FlashStore {
        flash: Flash::new_blocking(p.FLASH),
    };
    let beacon = Beacon::boot(&mut store, now_us());
    SHARED.lock(|cell| cell.replace(Some(Shared { beacon, store })));

    let pins = [
        Output::new(p.PIN_0, Level::Low),
        Output::new(p.PIN_1, Level::Low),
        Output::new(p.PIN_2, Level::Low),
        Output::new(p.PIN_3, Level::Low),
        Output::new(p.PIN_4, Level::Low),
        Output::new(p.PIN_5, Level::Low),
        Output::new(p.PIN_6, Level::Low),
        Output::new(p.PIN_7, Level::Low),
        Output::new(p.PIN_8, Level::Low),
        Output::new(p.PIN_9, Level::Low),
        Output::new(p.PIN_10, Level::Low),
        Output::new(p.PIN_11, Level::Low),
        Output::new(p.PIN_12, Level::Low),
        Output::new(p.PIN_13, Level::Low),
        Output::new(p.PIN_14, Level::Low),
        Output::new(p.PIN_15, Level::Low),
    ];
    let mut leds = PinDriver::new(pins);
    let mut pwm_config = PwmConfig::default();
    pwm_config.top = PWM_TOP;
    pwm_config.compare_a = 0;
    let mut dimmer = PwmDimmer::active_high(Pwm::new_output_a(p.PWM_SLICE0, p.PIN_16, pwm_config));

    let driver = Driver::new(p.USB, Irqs);
    let mut config = UsbConfig::new(USB_VID, USB_PID);
    config.manufacturer = Some("irbeacon");
    config.product = Some("irbeacon IR beacon");
    config.serial_number = Some("irbeacon-rp2040");
    config.max_power = 100;
    config.max_packet_size_0 = 64;
    config.composite_with_iads = true;
    config.device_class = 0xEF;
    config.device_sub_class = 0x02;
    config.device_protocol = 0x01;

    static CONFIG_DESC: StaticCell<[u8; 256]> = StaticCell::new();
    static BOS_DESC: StaticCell<[u8; 256]> = StaticCell::new();
    static MSOS_DESC: StaticCell<[u8; 64]> = StaticCell::new();
    static CONTROL_BUF: StaticCell<[u8; 64]> = StaticCell::new();
    static CDC_STATE: StaticCell<CdcState<'static>> = StaticCell::new();
    static HID_STATE: StaticCell<HidState<'static>> = StaticCell::new();
    let mut builder = Builder::new(
        driver,
        config,
        CONFIG_DESC.init([0; 256]),
        BOS_DESC.init([0; 256]),
        MSOS_DESC.init([0; 64]),
        CONTROL_BUF.init([0; 64]),
    );
    let cdc = CdcAcmClass::new(&mut builder, CDC_STATE.init(CdcState::new()), 64);
    let hid = HidReaderWriter::<_, HID_REPORT, HID_REPORT>::new(
        &mut builder,
        HID_STATE.init(HidState::new()),
        HidConfig {
            report_descriptor: &HID_DESCRIPTOR,
            request_handler: None,
            poll_ms: 1,
            max_packet_size: 64,
            hid_subclass: embassy_usb::class::hid::HidSubclass::No,
            hid_boot_protocol: embassy_usb::class::hid::HidBootProtocol::None,
        },
    );
    let usb = builder.build();
    spawner.spawn(usb_task(usb).expect("usb task slot"));
    spawner.spawn(cdc_task(cdc).expect("cdc task slot"));
    spawner.spawn(hid_task(hid).expect("hid task slot"));

    let mut brightness = None;
    loop {
        let now = now_us();
        let (mask, level, next) = SHARED.lock(|cell| {
            let guard = cell.borrow();
            match guard.as_ref() {
                Some(s) => (
                    s.beacon.mask_at(now),
                    s.beacon.config().brightness,
                    s.beacon.next_change_after(now),
                ),
                None => (0, 0, None),
            }
        });
        // GPIO writes are infallible on the RP2040; an error here could only be a driver bug.
        let _ = leds.show(mask);
        if brightness != Some(level) {
            let _ = dimmer.set(level);
            brightness = Some(level);
        }
        match next {
            Some(t) => {
                embassy_futures::select::select(Timer::at(Instant::from_micros(t)), CHANGED.wait())
                    .await;
            }
            None => CHANGED.wait().await,
        }
    }
}
