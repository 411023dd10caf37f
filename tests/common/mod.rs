pub mod white_reference;
