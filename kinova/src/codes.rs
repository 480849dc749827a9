//! The SDK's return codes, as its headers define them (`Kinova.API.USBCommLayerUbuntu.h`: 1,
//! 666, 1001–1022, 9999; `Kinova.API.USBCommandLayerUbuntu.h`: 2001–2015, 2100–2102;
//! `KinovaTypes.h`: 5001–5003). Every function of the SDK returns one of them as `int`.

/// Success.
pub const NO_ERROR_KINOVA: i32 = 1;
/// `InitAPI` with no arm on USB (the comm layer and libusb were found).
pub const ERROR_NO_DEVICE_FOUND: i32 = 1015;
/// `InitAPI` could not load the comm layer (`USBCommLayerUbuntu.so`) or its libusb.
pub const ERROR_LOAD_COMM_DLL: i32 = 2002;

const NAMES: &[(i32, &str)] = &[
    (1, "NO_ERROR_KINOVA"),
    (666, "UNKNOWN_ERROR"),
    (1001, "ERROR_LOAD_USB_LIBRARY"),
    (1002, "ERROR_OPEN_METHOD"),
    (1003, "ERROR_WRITE_METHOD"),
    (1004, "ERROR_READ_METHOD"),
    (1005, "ERROR_READ_INT_METHOD"),
    (1006, "ERROR_FREE_LIBRARY"),
    (1007, "ERROR_JACO_CONNECTION"),
    (1008, "ERROR_CLAIM_INTERFACE"),
    (1009, "ERROR_UNKNOWN_DEVICE"),
    (1010, "ERROR_NOT_INITIALIZED"),
    (1011, "ERROR_LIBUSB_NO_DEVICE"),
    (1012, "ERROR_LIBUSB_BUSY"),
    (1013, "ERROR_LIBUSB_NOT_SUPPORTED"),
    (1014, "ERROR_SENDPACKET_UNKNOWN"),
    (1015, "ERROR_NO_DEVICE_FOUND"),
    (1016, "ERROR_OPERATION_INCOMPLETED"),
    (1017, "ERROR_RS485_INVALID_HANDLE"),
    (1018, "ERROR_RS485_IO_PENDING"),
    (1019, "ERROR_RS485_NOT_ENOUGH_MEMORY"),
    (1020, "ERROR_RS485_TIMEOUT"),
    (1021, "ERROR_FUNCTION_NOT_ACCESSIBLE"),
    (1022, "ERROR_COMM_TIMEOUT"),
    (2001, "ERROR_INIT_API"),
    (2002, "ERROR_LOAD_COMM_DLL"),
    (2003, "JACO_NACK_FIRST"),
    (2004, "JACO_COMM_FAILED"),
    (2005, "JACO_NACK_NORMAL"),
    (2006, "ERROR_INIT_COMM_METHOD"),
    (2007, "ERROR_CLOSE_METHOD"),
    (2008, "ERROR_GET_DEVICE_COUNT_METHOD"),
    (2009, "ERROR_SEND_PACKET_METHOD"),
    (2010, "ERROR_SET_ACTIVE_DEVICE_METHOD"),
    (2011, "ERROR_GET_DEVICES_LIST_METHOD"),
    (2012, "ERROR_SEMAPHORE_FAILED"),
    (2013, "ERROR_SCAN_FOR_NEW_DEVICE"),
    (2014, "ERROR_GET_ACTIVE_DEVICE_METHOD"),
    (2015, "ERROR_OPEN_RS485_ACTIVATE"),
    (2100, "ERROR_INVALID_PARAM"),
    (2101, "ERROR_API_NOT_INITIALIZED"),
    (2102, "ERROR_INIT_DATA_STRUCTURES_METHOD"),
    (5001, "ERROR_UNKNOWFILE"),
    (5002, "ERROR_MEMORY"),
    (5003, "ERROR_FILEREADING"),
    (9999, "ERROR_NACK_RECEIVED"),
];

/// The header's name of `code`, or `"an unknown code"`.
pub fn name(code: i32) -> &'static str {
    NAMES
        .iter()
        .find(|(c, _)| *c == code)
        .map_or("an unknown code", |(_, n)| n)
}

/// What a person can check for `code` (empty when the name says it all).
pub fn hint(code: i32) -> &'static str {
    match code {
        ERROR_NO_DEVICE_FOUND | 1011 => {
            "no MICO on USB: is it switched on and its USB cable in, and is the udev rule \
             (10-kinova-arm.rules, vendor 22cd) installed so this user may open it?"
        }
        ERROR_LOAD_COMM_DLL | 1001 => {
            "the command layer could not load USBCommLayerUbuntu.so or its libusb: is the comm \
             layer in the SDK folder beside the command layer, and Debian's libusb-1.0-0 installed?"
        }
        1008 | 1012 => {
            "another program holds the arm's USB interface (a kinova-ros driver still running?)"
        }
        1007 | 1022 | 1020 | 2004 => "the arm stopped answering: check its USB cable and power",
        2101 => "InitAPI was not called or failed before",
        _ => "",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_has_one_name() {
        assert_eq!(name(1015), "ERROR_NO_DEVICE_FOUND");
        assert_eq!(name(2002), "ERROR_LOAD_COMM_DLL");
        assert_eq!(name(1), "NO_ERROR_KINOVA");
        assert_eq!(name(42), "an unknown code");
        let mut codes: Vec<i32> = NAMES.iter().map(|(c, _)| *c).collect();
        codes.dedup();
        assert_eq!(codes.len(), NAMES.len(), "sorted and unique");
        assert!(NAMES.windows(2).all(|w| w[0].0 < w[1].0));
        assert!(!hint(ERROR_NO_DEVICE_FOUND).is_empty());
    }
}
